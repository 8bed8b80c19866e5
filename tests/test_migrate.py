"""``alice-il results migrate`` carries rows across a pure refactor and refuses anything else.

The "old code" is simulated by re-keying freshly computed rows to another code digest (as if an
edit of the package had changed the digest and nothing else): migrating them must recompute a
sample, find it bit-identical and re-key every row; one edited number in a sampled row must stop
the whole migration and write nothing."""

from __future__ import annotations

from pathlib import Path

import pytest

from alice_il import cli
from alice_il.experiments import migrate
from alice_il.experiments.config import RunConfig
from alice_il.experiments.runner import cell_keys, row_key, run_cell
from alice_il.experiments.store import Store, row_digest

OLD = "0123456789abcdef"
CELLS = [RunConfig(env="CartPole-v1", algo=a, demos=2, steps=50, eval_episodes=2, heldout=1, hidden=(8,), params=p)
         for a, p in (("bc", {}), ("dagger", {"rounds": 2, "episodes": 2}))]
SEEDS = [0, 1, 2]


def _old_rows(tmp_path: Path, seeds: dict[str, list[int]]) -> Path:
    """A store whose rows of each suite (its seeds) were made by "old code" (digest OLD) and reproduce today."""
    fresh = Store(tmp_path / "fresh.sqlite")
    old = Store(tmp_path / "data" / "results.sqlite")
    for suite, block in seeds.items():
        for cfg in CELLS:
            run_cell(cfg, block, store=fresh, suite=suite, progress=False)
        entries = []
        for _key, row, _suites in fresh.entries(suite):
            row = {**row, "code_digest": OLD}
            row["row_digest"] = row_digest(row)
            entries.append((row_key(row["config"], OLD, row["expert_digest"]), "ck", row["config"], row))
        old.put_many(entries, suite)
    fresh.close()
    old.close()
    return tmp_path / "data" / "results.sqlite"


@pytest.fixture()
def old_store(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Suite ``t``'s rows (seeds 0-2) made by "old code"."""
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    return _old_rows(tmp_path, {"t": SEEDS})


def test_a_pure_refactor_migrates_every_row_after_a_sample(old_store: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["results", "migrate", "--suite", "t"]) == 0
    err = capsys.readouterr().err
    assert "6 stale rows in 2 cells" in err and "recomputed 2 rows" in err and "6 rows written" in err
    store = Store(old_store, read_only=True)
    for cfg in CELLS:
        keys = cell_keys(cfg, SEEDS)
        rows = {s: store.get(k) for s, k in keys.items()}
        assert all(r is not None for r in rows.values())  # every seed is found under today's key
        assert "migrated_from" not in rows[0]  # the sampled seed is the recomputed row itself
        for s in (1, 2):
            assert rows[s]["migrated_from"]["code_digest"] == OLD
            assert rows[s]["migration_verified_by"] == [keys[0]]
            assert rows[s]["row_digest"] == row_digest(rows[s])
        assert set(store.suites_of(keys[2])) == {"t"}
    assert len(store.entries("t")) == 12  # the old rows stay beside the migrated ones
    store.close()
    out = old_store.parent / "current.jsonl"
    assert cli.main(["results", "--suite", "t", "--current", "--export", str(out)]) == 0  # what a release ships
    assert len(out.read_text().splitlines()) == 6
    assert cli.main(["results", "migrate", "--suite", "t"]) == 0  # a second migration finds nothing to do
    assert "nothing to migrate: 12 rows current" in capsys.readouterr().err


def test_a_changed_row_blocks_the_whole_migration(old_store: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = Store(old_store)
    key, row, _ = next(e for e in store.entries("t") if e[1]["algo"] == "dagger" and e[1]["seed"] == 0)
    edited = {**row, "return_mean": row["return_mean"] + 1.0}
    edited["row_digest"] = row_digest(edited)
    store.db.execute("UPDATE results SET row = json(?) WHERE key = ?", (__import__("json").dumps(edited), key))
    store.db.commit()
    before = len(store.entries())
    store.close()
    assert cli.main(["results", "migrate", "--suite", "t"]) == 1
    err = capsys.readouterr().err
    assert "DIFFERS" in err and "dagger" in err and "return_mean" in err and "nothing migrated" in err
    store = Store(old_store, read_only=True)
    assert len(store.entries()) == before  # nothing written
    store.close()


def test_rows_from_another_machine_type_are_left_to_bench(old_store: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Bit-identity holds on one machine type: a row made on another CPU cannot prove a refactor here."""
    import json

    store = Store(old_store)
    for key, row, _ in store.entries("t"):
        if row["algo"] == "dagger":
            edited = {**row, "platform": {**row["platform"], "cpu": "Another CPU"}}
            edited["row_digest"] = row_digest(edited)
            store.db.execute("UPDATE results SET row = json(?) WHERE key = ?", (json.dumps(edited), key))
    store.db.commit()
    store.close()
    assert cli.main(["results", "migrate", "--suite", "t", "--dry-run"]) == 0
    err = capsys.readouterr().err
    assert "3 stale rows in 1 cells" in err and "3 left to bench" in err and "made on another machine type (Another CPU" in err


def test_dry_run_verifies_and_writes_nothing(old_store: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["results", "migrate", "--suite", "t", "--dry-run", "--per-cell", "2"]) == 0
    assert "recomputed 4 rows" in capsys.readouterr().err
    store = Store(old_store, read_only=True)
    assert len(store.entries()) == 6
    store.close()


@pytest.mark.parametrize("argv, message", [
    (["results", "migrate"], "needs --suite"),
    (["results", "migrate", "--suite", "nope"], "no stored rows belong to suite 'nope'"),
    (["results", "migrate", "--suite", "t", "--per-cell", "0"], "--per-cell must be >= 1"),
    (["results", "--suite", "t", "--suite", "u"], "give one"),
    (["results", "--dry-run"], "are for `alice-il results migrate`"),
])
def test_bad_migrate_input_is_one_line(old_store: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
                                       message: str) -> None:
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err


def test_plan_groups_by_cell_and_samples_the_lowest_seeds(old_store: Path) -> None:
    store = Store(old_store, read_only=True)
    p = migrate.plan(store, ["t"], per_cell=2)
    store.close()
    assert sorted(c.cfg.algo for c in p.cells) == ["bc", "dagger"]
    assert all(sorted(c.rows) == SEEDS and c.sample == [0, 1] for c in p.cells)


def test_a_cell_two_suites_share_is_sampled_on_each_suites_seeds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """The same configs on a calibration block (seeds 0-1) and a confirmation block (1000-1001): the
    lowest seed of each block is recomputed, so a migration checks both."""
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    path = _old_rows(tmp_path, {"cal": [0, 1], "conf": [1000, 1001]})
    store = Store(path, read_only=True)
    p = migrate.plan(store, ["cal", "conf"])
    assert len(p.cells) == 2 and all(sorted(c.rows) == [0, 1, 1000, 1001] and c.sample == [0, 1000] for c in p.cells)
    assert [c.sample for c in migrate.plan(store, ["conf"]).cells] == [[1000], [1000]]  # only the suite asked for
    store.close()
    assert cli.main(["results", "migrate", "--suite", "cal", "--suite", "conf"]) == 0
    assert "8 stale rows in 2 cells" in capsys.readouterr().err
    store = Store(path, read_only=True)
    row = store.get(cell_keys(CELLS[1], [1001])[1001])
    assert row is not None and row["migration_verified_by"] == sorted(cell_keys(CELLS[1], [0, 1000]).values())
    store.close()
