"""Rows know the code, the expert and the data that made them, and are never reused for others.

One test per way a stored row could outlive what made it: the code changed, the expert was
replaced, a scripted expert was edited in place, an expert copied another's card id, and
``alice-il run`` recomputing a suite's row. Plus the store's schema guard and its claims.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from alice_il import cli
from alice_il.experiments import bench, provenance, runner
from alice_il.experiments.config import ConfigError, RunConfig
from alice_il.experiments.store import Store
from alice_il.experts import load_expert

SUITE = ('description = "tiny"\nseeds = 2\n[defaults]\ndemos = 3\nsteps = 200\neval_episodes = 3\nheldout = 1\n'
         '[[grid]]\nenv = "CartPole-v1"\nalgo = ["expert", "bc"]\n')


@pytest.fixture(autouse=True)
def _own_data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))


def _suite(tmp_path: Path, text: str = SUITE) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


def _rows(store_path: Path) -> list[dict]:
    s = Store(store_path)
    try:
        return s.rows("tiny")
    finally:
        s.close()


def _bench(suite: Path, out: Path, *extra: str) -> None:
    assert cli.main(["bench", str(suite), "--out", str(out), "--quiet", "--workers", "1", *extra]) == 0


def _count_trainings(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    from dataclasses import replace

    from alice_il.algorithms import api

    calls: list[int] = []
    api.load_builtin()
    real = api.REGISTRY["bc"]

    def counting(task: api.TrainInputs, cfg: object) -> api.TrainResult:
        calls.append(len(task.members))
        return real.train(task, cfg)

    monkeypatch.setitem(api.REGISTRY, "bc", replace(real, train=counting))
    return calls


def test_every_row_records_its_provenance(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _bench(_suite(tmp_path), tmp_path / "out")
    rows = _rows(Path(os.environ["ALICE_IL_DATA"]) / "results.sqlite")
    bc = [r for r in rows if r["algo"] == "bc"]
    assert len(bc) == 2
    for r in bc:
        assert r["code_digest"] == provenance.code_digest("bc")
        assert r["expert_digest"] and r["demos_digest"] and r["platform"]["cpu"]
    assert bc[0]["demos_digest"] != bc[1]["demos_digest"]  # each seed has its own demonstrations
    capsys.readouterr()


def test_code_digest_is_kept_on_disk_only_while_every_source_file_is_unchanged(tmp_path: Path,
                                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The memo under the data folder is read while each file's path, mtime_ns and size are as
    recorded (a forged entry is then believed: proof it is read), and never once any of them moves."""
    root = tmp_path / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "a.py").write_text("X = 1\n")
    (root / "sub" / "__init__.py").write_text("Y = 2\n")
    digest = provenance.code_digest.__wrapped__
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "no-data-folder"))
    fresh = digest(None, root)  # no data folder: computed, nothing written
    assert not (tmp_path / "no-data-folder").exists()
    data = tmp_path / "data"
    data.mkdir()
    monkeypatch.setenv("ALICE_IL_DATA", str(data))
    assert digest(None, root) == fresh
    memo_file = data / provenance.DIGEST_CACHE
    memo = json.loads(memo_file.read_text())
    assert memo[str(root)]["digests"] == {"None": fresh}
    memo[str(root)]["digests"]["None"] = "forged"
    memo_file.write_text(json.dumps(memo))
    assert digest(None, root) == "forged"
    st = (root / "a.py").stat()
    os.utime(root / "a.py", ns=(st.st_atime_ns, st.st_mtime_ns + 1))  # same text, another mtime
    assert digest(None, root) == fresh
    memo_file.write_text("{torn")
    (root / "a.py").write_text("X = 10\n")  # same mtime possible on a coarse clock: the size differs
    changed = digest(None, root)
    assert changed != fresh and json.loads(memo_file.read_text())[str(root)]["digests"] == {"None": changed}


def test_code_digest_follows_result_affecting_source(tmp_path: Path) -> None:
    root = tmp_path / "alice_il"
    shutil.copytree(provenance.PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__", "zoo"))
    digest = provenance.code_digest.__wrapped__
    algos = ("bc", "dagger", "alice", "alice-fail")

    def digests() -> dict[str | None, str]:
        return {a: digest(a, root) for a in (None, *algos)}

    before = digests()
    assert len(set(before.values())) == len(before)  # each algorithm's rows have their own digest
    (root / "experiments" / "report.py").write_text("# the report cannot change a row\n")
    presets = root / "experiments" / "presets.py"
    presets.write_text(presets.read_text().replace('"calibration": "', '"calibration": "re-measured: ', 1))
    fit = root / "learner_config.py"  # FitConfig, which the fitting code (imported by the runner) reads
    text = fit.read_text()
    edited = text.replace('"""', '"""Edited documentation. ', 1) + "\n# a comment\n"
    assert "eval_every: int = 1_000\n" in edited
    edited = edited.replace("eval_every: int = 1_000\n", 'eval_every: int = 1_000\n    """An edited field docstring."""\n', 1)
    fit.write_text(edited)
    assert digests() == before  # documentation (field docstrings too) and comments change no row
    fail = root / "algorithms" / "alice" / "fail_loss.py"
    fail.write_text(fail.read_text() + "\nX = 1\n")
    after = digests()
    assert [a for a in before if after[a] != before[a]] == [None, "alice-fail"]  # BC's rows stay valid
    fit.write_text(text.replace("eval_every: int = 1_000", "eval_every: int = 500"))
    assert all(v != after[a] for a, v in digests().items())  # the runner imports fit: every row changes


def test_code_change_reruns_and_reuse_stale_marks_the_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    suite, out = _suite(tmp_path), tmp_path / "out"
    _bench(suite, out)
    calls = _count_trainings(monkeypatch)
    _bench(suite, out)
    assert calls == []  # same code: every row comes from the store
    monkeypatch.setattr(runner, "code_digest", lambda algo=None: "0123456789abcdef")  # "the code changed"
    _bench(suite, out, "--reuse-stale")
    assert calls == []
    report = (out / "report.md").read_text()
    assert "rows are stale" in report
    _bench(suite, out)
    assert calls == [2]  # without the flag the new code recomputes both seeds
    capsys.readouterr()


def _export_copy(tmp_path: Path, name: str) -> Path:
    from alice_il.experts.load import ZOO

    d = tmp_path / name
    shutil.copytree(ZOO / "CartPole-v1", d)
    return d


def _perturb_weights(d: Path) -> None:
    """Other weights for the same card (re-signed, so the file loads): a 'replaced' expert."""
    import hashlib

    import torch
    from safetensors.torch import load_file, save_file

    t = load_file(str(d / "weights.safetensors"))
    last = max(int(k.split(".")[1]) for k in t if k.startswith("layers."))
    for k in (f"layers.{last}.weight", f"layers.{last}.bias"):
        t[k] = -t[k]  # the opposite action everywhere
    save_file(t, str(d / "weights.safetensors"))
    card = json.loads((d / "card.json").read_text())
    card["weights_sha256"] = hashlib.sha256((d / "weights.safetensors").read_bytes()).hexdigest()
    (d / "card.json").write_text(json.dumps(card))
    assert torch  # imported for safetensors.torch


def test_replaced_expert_or_copied_card_id_is_a_new_row(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    d = _export_copy(tmp_path, "exp")
    suite, out = _suite(tmp_path, SUITE.replace("heldout = 1\n", f"heldout = 1\nexpert = {json.dumps(str(d))}\n")), tmp_path / "out"
    _bench(suite, out)
    first = {(r["algo"], r["seed"]): r for r in _rows(Path(os.environ["ALICE_IL_DATA"]) / "results.sqlite")}
    old_digest = load_expert(str(d), "CartPole-v1").card["weights_sha256"]
    _perturb_weights(d)  # same directory, same card id, other weights
    assert json.loads((d / "card.json").read_text())["id"] == load_expert(str(d), "CartPole-v1").id
    runner._expert_digest_of.cache_clear()
    calls = _count_trainings(monkeypatch)
    _bench(suite, out)
    assert calls == [2]  # recomputed, not read back
    rows = [r for r in Store(Path(os.environ["ALICE_IL_DATA"]) / "results.sqlite").rows("tiny")]
    new = [r for r in rows if r["expert_digest"] != first[("bc", 0)]["expert_digest"]]
    assert {r["algo"] for r in new} == {"expert", "bc"} and old_digest
    # the expert's own return was measured again, not taken from the cache of the other weights
    assert {r["expert_return_mean"] for r in new} != {first[("expert", 0)]["expert_return_mean"]}
    capsys.readouterr()


def test_scripted_expert_edited_in_place_is_a_new_row(tmp_path: Path) -> None:
    """Two CLI processes, the expert's module edited in between: the second does not reuse the first's row."""
    mod = tmp_path / "myexpert.py"
    mod.write_text("import numpy as np\n\ndef policy(obs):\n    obs = np.asarray(obs)\n"
                   "    return (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64)\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    args = [sys.executable, "-m", "alice_il.cli", "run", "--env", "CartPole-v1", "--algo", "expert", "--expert",
            "myexpert:policy", "--eval-episodes", "3", "--json"]
    a = json.loads(subprocess.run(args, env=env, capture_output=True, text=True, check=True).stdout.splitlines()[-1])
    mod.write_text(mod.read_text().replace("> 0", "< 0"))  # a (much worse) edit of the same function
    b = json.loads(subprocess.run(args, env=env, capture_output=True, text=True, check=True).stdout.splitlines()[-1])
    assert a["expert_digest"] != b["expert_digest"]
    assert b["expert_return_mean"] < 100 < a["expert_return_mean"]
    assert b["normalized_score"] > 0.5  # measured against its own (new) expert return, not the cached 500


def test_run_reproduces_a_suite_row_without_relabelling_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    suite, out = _suite(tmp_path), tmp_path / "out"
    _bench(suite, out)
    capsys.readouterr()
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", "bc", "--seed", "1", "--demos", "3", "--steps", "200",
                     "--eval-episodes", "3", "--set", "heldout=1", "--json"]) == 0
    err = capsys.readouterr().err
    assert "reproduced the stored row" in err and "tiny" in err
    rows = _rows(Path(os.environ["ALICE_IL_DATA"]) / "results.sqlite")
    assert sorted((r["algo"], r["seed"]) for r in rows) == [("bc", 0), ("bc", 1), ("expert", 0), ("expert", 1)]


def test_an_old_store_is_refused_with_the_fix(tmp_path: Path) -> None:
    p = tmp_path / "results.sqlite"
    db = sqlite3.connect(p)
    db.execute("CREATE TABLE results (key TEXT PRIMARY KEY, cell TEXT, suite TEXT, env TEXT, algo TEXT, seed INTEGER,"
               " config TEXT, row TEXT, created REAL)")
    db.commit()
    db.close()
    with pytest.raises(ConfigError, match="older alice-il.*move it aside"):
        Store(p)


def test_a_job_claimed_by_another_live_process_is_not_computed_twice(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str],
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    suite = _suite(tmp_path, SUITE.replace('["expert", "bc"]', '"bc"'))
    cell = RunConfig(env="CartPole-v1", algo="bc", demos=3, steps=200, eval_episodes=3, heldout=1)
    keys = runner.cell_keys(cell, [0, 1])
    store = Store()
    job = bench.stable_hash(sorted(keys.values()), n=20)
    other = os.getppid()  # a live process that is not this one holds the claim
    store.db.execute("INSERT INTO claims VALUES (?, ?, ?, ?)", (job, other, socket.gethostname(), time.time()))
    store.db.commit()
    computed = []
    monkeypatch.setattr(bench, "compute", lambda j: computed.append(j) or [])
    monkeypatch.setattr(bench, "run_jobs", lambda jobs, on_done, **kw: computed.extend(jobs))

    def finish_elsewhere() -> None:  # the other process finishes the cell and releases its claim
        time.sleep(1.0)
        s = Store()
        rows = runner.run_cell(cell, [0, 1], progress=False)
        s.put_many([(keys[r["seed"]], runner.config_key(r["config"]), r["config"], r) for r in rows], None)
        s.db.execute("DELETE FROM claims WHERE job = ?", (job,))
        s.db.commit()
        s.close()

    import threading

    t = threading.Thread(target=finish_elsewhere)
    t.start()
    out = bench.run_suite(str(suite), out=tmp_path / "out", progress=False, workers=1, store=store)
    t.join()
    assert computed == []  # this run computed nothing: it waited for the other one's rows
    assert (out / "results.csv").read_text().count("\n") == 3
    capsys.readouterr()


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_workers_exit_when_bench_is_killed(tmp_path: Path) -> None:
    suite = _suite(tmp_path, textwrap.dedent('''\
        description = "slow"
        seeds = 1
        [defaults]
        demos = 3
        steps = 200000
        eval_episodes = 3
        heldout = 0
        [[grid]]
        env = "CartPole-v1"
        algo = "bc"
        hidden = [[64], [65]]
        '''))
    env = {**os.environ, "ALICE_IL_DATA": str(tmp_path / "data")}
    p = subprocess.Popen([sys.executable, "-m", "alice_il.cli", "bench", str(suite), "--quiet", "--workers", "2"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children() -> list[int]:
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(p.pid)], capture_output=True, text=True).stdout
        return [int(x) for x in out.split()]

    deadline = time.time() + 60
    while len(children()) < 2 and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(3)  # let the workers get past their imports into the training
    kids = children()
    assert kids, "bench started no workers"
    p.kill()
    p.wait()

    def alive() -> list[int]:
        return [k for k in kids if Path(f"/proc/{k}").exists() and "Z" not in Path(f"/proc/{k}/stat").read_text().split()[2]]

    deadline = time.time() + 20  # each worker's watchdog checks its parent every second
    while alive() and time.time() < deadline:
        time.sleep(0.5)
    assert alive() == [], f"workers {alive()} outlived the killed bench"
    conn = sqlite3.connect(tmp_path / "data" / "results.sqlite")
    assert conn.execute("SELECT COUNT(*) FROM results").fetchone()[0] == 0


def test_expert_training_code_is_in_no_row_digest() -> None:
    """Training an expert (``experts/training/``: recipes, the trainer, the SBX learners; and its
    entry points train.py and recipes.py) changes no row: a row names its expert by the weights'
    digest, so editing the trainer must not invalidate the store."""
    from alice_il.experiments.provenance import PACKAGE, algorithm_sources

    training = {f.relative_to(PACKAGE).as_posix() for f in (PACKAGE / "experts" / "training").rglob("*.py")}
    assert {"experts/training/train.py", "experts/training/recipes.py", "experts/training/_sbx.py"} <= training
    for algo in (None, "bc", "alice-fail"):
        used = {f.relative_to(PACKAGE).as_posix() for f in algorithm_sources(algo)}
        assert not used & (training | {"experts/train.py", "experts/recipes.py"})
        assert "experts/_sb3.py" in used  # SB3 .zip experts are loaded through it at row time
        assert "experts/exported.py" in used and "experts/__init__.py" in used


def test_a_process_refuses_to_name_code_that_changed_on_disk_after_it_started(tmp_path: Path,
                                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A result-affecting file removed (added, edited) after this process imported the package, or an edit of
    the rules that say which files count, makes ``code_digest`` refuse: the row would record the
    digest of code the process is not running. A file that cannot change a row may change, and so
    may another algorithm's own file."""
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    digest = provenance.code_digest.__wrapped__
    imported = provenance._source_stats(provenance.PACKAGE)
    assert digest("bc") == provenance.code_digest("bc")
    report_edited = [[p, m + (1 if p == "experiments/report.py" else 0), n] for p, m, n in imported]
    monkeypatch.setattr(provenance, "_IMPORTED_STATS", report_edited)
    assert digest("bc") == provenance.code_digest("bc")  # the report cannot change a row
    sqil_edited = [[p, m + (1 if p == "algorithms/sqil.py" else 0), n] for p, m, n in imported]
    monkeypatch.setattr(provenance, "_IMPORTED_STATS", sqil_edited)
    assert digest("bc") == provenance.code_digest("bc")  # another algorithm's own file
    with pytest.raises(RuntimeError, match=r"source changed on disk while this process ran \(algorithms/sqil.py\)"):
        digest("sqil")
    for then, moved in [([*imported, ["algorithms/since_removed.py", 1, 1]], "algorithms/since_removed.py"),
                        ([[p, m - 1 if p == "learner_config.py" else m, n] for p, m, n in imported], "learner_config.py"),
                        ([[p, m, n + 1 if p == provenance._SELF else n] for p, m, n in imported], provenance._SELF)]:
        monkeypatch.setattr(provenance, "_IMPORTED_STATS", then)
        with pytest.raises(RuntimeError, match=f"source changed on disk while this process ran \\({moved}\\).*restart"):
            digest("bc")
