"""The store and the data folder protect their rows.

* a read (``results``, ``bench --report-only``) never creates or alters a store: a foreign SQLite
  file, a corrupt ``meta.schema`` or a missing table is refused in one line and left byte-for-byte
  as it was, on reads and on writes; a missing store reads as no rows and creates nothing;
* an imported row is verified: its content hash (``row_digest``) must match its fields, so an
  edited metric is refused; a row without one needs ``--allow-unverified``;
* hostile files are one line (exit 2): random bytes, truncated gzip, 100,000-deep JSON, wrong
  types, in an export file, an expert card or the store;
* nothing under the data folder is written through a symlink that leads out of it, and an
  ``ALICE_IL_DATA`` symlink loop is one line;
* a FIFO (or other special file) is refused wherever a file is read by name, without blocking.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from alice_il import cli
from alice_il.experiments.config import ConfigError
from alice_il.experiments.store import SCHEMA, Store, row_digest
from alice_il.experts.load import ZOO
from alice_il.utils import atomic_write_text, inside_data

RUN = ["run", "--env", "CartPole-v1", "--algo", "random", "--eval-episodes", "1", "--json"]
SUITE = ('description = "t"\nseeds = 1\n[defaults]\ndemos = 2\nsteps = 20\neval_episodes = 1\nheldout = 0\n'
         '[[grid]]\nenv = "CartPole-v1"\nalgo = "random"\n')


def _main(argv: list[str], capsys: pytest.CaptureFixture[str], seconds: int = 60) -> tuple[int, list[str]]:
    """``cli.main(argv)`` under an alarm (a blocking open fails the test instead of hanging it);
    returns the exit code and the non-empty stderr lines."""
    def hung(*_: object) -> None:
        raise TimeoutError(f"alice-il {' '.join(argv)} hung")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(seconds)
    try:
        capsys.readouterr()
        code = cli.main([str(a) for a in argv])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return code, [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], pattern: str) -> str:
    import re

    argv = [str(a) for a in argv]
    code, lines = _main(argv, capsys)
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (code, lines)
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


def _md5(p: Path) -> str:
    return hashlib.md5(p.read_bytes()).hexdigest()


def _tree(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


@pytest.fixture
def data(tmp_path, monkeypatch):
    d = tmp_path / "data"
    monkeypatch.setenv("ALICE_IL_DATA", str(d))
    return d


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    """An export file of two real rows (random policy, seeds 0 and 1), made once."""
    root = tmp_path_factory.mktemp("export")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ALICE_IL_DATA", str(root / "data"))
        for seed in ("0", "1"):
            assert cli.main([*RUN, "--seed", seed]) == 0
        assert cli.main(["results", "--export", str(root / "rows.jsonl")]) == 0
    return root / "rows.jsonl"


# --- 1. reads never create or alter a store; a foreign store is refused untouched -----------------


def _foreign(db: sqlite3.Connection) -> None:
    db.execute("CREATE TABLE users (id INTEGER, name TEXT)")
    db.execute("INSERT INTO users VALUES (1, 'ada')")


def _meta(value: object, *, tables: bool = True):
    def make(db: sqlite3.Connection) -> None:
        if tables:
            db.executescript(SCHEMA)  # every table, as a real store has
        else:
            db.execute("CREATE TABLE meta (k TEXT PRIMARY KEY, v TEXT NOT NULL)")
        db.execute("INSERT INTO meta VALUES ('schema', ?)", (value,))
    return make


def _meta_other_columns(db: sqlite3.Connection) -> None:
    db.execute("CREATE TABLE meta (name TEXT, value TEXT)")
    db.execute("INSERT INTO meta VALUES ('schema', '2')")


def _meta_without_schema(db: sqlite3.Connection) -> None:
    db.execute("CREATE TABLE meta (k TEXT PRIMARY KEY, v TEXT NOT NULL)")
    db.execute("INSERT INTO meta VALUES ('owner', 'someone')")


def _schema_1(db: sqlite3.Connection) -> None:
    db.execute("CREATE TABLE results (key TEXT PRIMARY KEY, row TEXT)")


def _view_only(db: sqlite3.Connection) -> None:
    db.execute("CREATE VIEW v AS SELECT 1 AS one")


def _application_id(db: sqlite3.Connection) -> None:
    db.execute("PRAGMA application_id = 1234")


def _user_version(db: sqlite3.Connection) -> None:
    db.execute("PRAGMA user_version = 7")


def _ours_with_a_view(db: sqlite3.Connection) -> None:
    _meta("2")(db)
    db.execute("CREATE VIEW extra AS SELECT key FROM results")


STORES = [
    ("view-only", _view_only, r"not an alice-il results store \(it holds view v\)"),
    ("application-id", _application_id, r"not an alice-il results store \(application_id 0x4d2, not alice-il's"),
    ("user-version", _user_version, r"not an alice-il results store \(no tables, but user_version 7\)"),
    ("ours-with-a-view", _ours_with_a_view, r"not an alice-il results store \(it holds view extra\)"),
    ("foreign", _foreign, r"not an alice-il results store \(tables users, no meta table\); it is left untouched"),
    ("meta-other-columns", _meta_other_columns, r"not an alice-il results store \(its meta table is not alice-il's"),
    ("meta-without-schema", _meta_without_schema, r"not an alice-il results store \(its meta table has no schema"),
    ("schema-abc", _meta("abc"), r"meta.schema = 'abc', not a store schema number"),
    ("schema-empty", _meta(""), r"meta.schema = '', not a store schema number"),
    ("schema-future", _meta("99"), r"store schema 99; this alice-il reads up to 2: upgrade"),
    ("schema-0", _meta("0"), r"has store schema 0; this alice-il reads complete stores of schema 2"),
    ("tables-missing", _meta("2", tables=False), r"has no claims, members, refs, results table"),
    ("schema-1", _schema_1, r"has a results table and no meta table: a store of an older alice-il \(schema 1"),
]
COMMANDS = [
    ("results", ["results"]),
    ("results-json-suite", ["results", "--json", "--suite", "x"]),
    ("results-export", ["results", "--export", "{tmp}/out.jsonl"]),
    ("results-import", ["results", "--import", "{export}"]),
    ("report-only", ["bench", "{suite}", "--report-only", "--out", "{tmp}/rep"]),
    ("run", RUN),
]


@pytest.mark.parametrize("command", COMMANDS, ids=[c[0] for c in COMMANDS])
@pytest.mark.parametrize("store", STORES, ids=[s[0] for s in STORES])
def test_a_store_that_is_not_ours_is_refused_and_left_byte_for_byte(store, command, data, tmp_path, export, capsys):
    _, make, pattern = store
    data.mkdir()
    path = data / "results.sqlite"
    with sqlite3.connect(path) as db:
        make(db)
    db.close()
    before = _md5(path)
    (tmp_path / "t.toml").write_text(SUITE)
    argv = [a.replace("{tmp}", str(tmp_path)).replace("{export}", str(export)).replace("{suite}", str(tmp_path / "t.toml"))
            for a in command[1]]
    _refused(argv, capsys, pattern)
    assert _md5(path) == before
    assert sorted(p.name for p in data.iterdir()) == ["results.sqlite"]  # no journal, no other file
    assert not (tmp_path / "out.jsonl").exists() and not (tmp_path / "rep" / "report.md").exists()


def test_a_stored_row_that_is_not_json_is_one_line(data, capsys):
    assert _main(RUN, capsys)[0] == 0
    with sqlite3.connect(data / "results.sqlite") as db:
        db.execute("UPDATE results SET row = ?", ("[" * 100_000,))
    db.close()
    _refused(["results"], capsys, r"row \w+ is corrupt \(JSON nested deeper than 64 levels\)")


READS = [
    ("results", ["results"], 0, r"0 of 0 rows \(no results store at .*results.sqlite yet\)"),
    ("results-csv", ["results", "--csv"], 0, r"0 of 0 rows \(no results store"),
    ("results-suite", ["results", "--suite", "regimes"], 2, r"--suite 'regimes': no stored rows belong to it"),
    ("results-export", ["results", "--export", "{tmp}/out.jsonl"], 0, r"exported 0 rows"),
    ("report-only", ["bench", "{suite}", "--report-only", "--out", "{tmp}/rep"], 2, r"--report-only: no stored rows"),
]


@pytest.mark.parametrize("case", READS, ids=[c[0] for c in READS])
def test_a_read_of_a_missing_store_creates_nothing(case, data, tmp_path, capsys):
    import re

    _, argv, want, pattern = case
    (tmp_path / "t.toml").write_text(SUITE)
    argv = [a.replace("{tmp}", str(tmp_path)).replace("{suite}", str(tmp_path / "t.toml")) for a in argv]
    code, lines = _main(argv, capsys)
    assert code == want and len(lines) == 1 and re.search(pattern, lines[0]), (code, lines)
    assert not (data / "results.sqlite").exists()
    if argv[0] == "results":
        assert not data.exists(), _tree(data)  # a pure read creates not even the data folder


def test_a_read_only_store_cannot_be_written_through_the_api(data, capsys):
    assert _main(RUN, capsys)[0] == 0
    path = data / "results.sqlite"
    before = _md5(path)
    store = Store(path, read_only=True)
    assert len(store.rows()) == 1
    with pytest.raises(sqlite3.OperationalError, match="readonly|read-only"):
        store.add_member([store.entries()[0][0]], "other")
    store.close()
    empty = Store(data / "none.sqlite", read_only=True)
    assert empty.rows() == [] and not (data / "none.sqlite").exists()
    empty.close()
    assert _md5(path) == before


# --- 2. imported rows are verified by their content hash -------------------------------------------


def _edit(export: Path, tmp_path: Path, change) -> Path:
    lines = export.read_text().splitlines()
    entry = json.loads(lines[1])
    change(entry["row"])
    out = tmp_path / "edited.jsonl"
    out.write_text(lines[0] + "\n" + json.dumps(entry) + "\n")
    return out


EDITS = [
    ("return_mean", lambda r: r.update(return_mean=r["return_mean"] + 100), r"its content hash does not match"),
    ("normalized_score", lambda r: r.update(normalized_score=1.0), r"its content hash does not match"),
    ("expert_return", lambda r: r.update(expert_return_mean=0.0), r"its content hash does not match"),
    ("added-field", lambda r: r.update(note="better"), r"its content hash does not match"),
    ("digest-zeroed", lambda r: r.update(row_digest="0" * 20), r"row_digest 0{20}, its fields hash to"),
    ("config", lambda r: r["config"].update(steps=7), r"key \w+ does not match its row"),
    ("digest-type", lambda r: r.update(row_digest=5), r"row.row_digest must be a string or null, got an integer"),
    ("no-digest", lambda r: r.pop("row_digest"), r"1 of 2 rows carry no row_digest \(first: line 2, row \w+\).*"
                                                  r"--allow-unverified"),
]


@pytest.mark.parametrize("case", EDITS, ids=[c[0] for c in EDITS])
def test_an_edited_import_is_refused_naming_the_row_and_nothing_is_written(case, export, data, tmp_path, capsys):
    _, change, pattern = case
    path = _edit(export, tmp_path, change)
    key = json.loads(path.read_text().splitlines()[1])["key"]
    line = _refused(["results", "--import", path], capsys, pattern)
    assert (key in line) if case[0] != "digest-type" else f"{path}:2: not a row" in line
    assert not data.exists()  # the good first line was not written either


def test_timing_fields_are_outside_the_hash_and_unverified_rows_need_consent(export, data, tmp_path, capsys):
    timed = _edit(export, tmp_path, lambda r: r.update(wall_s=123.0, platform={"cpu": "other"}))
    assert _main(["results", "--import", timed], capsys) == (0, [f"imported 2 new rows of 2 from {timed} into "
                                                                  f"{data / 'results.sqlite'}"])
    shutil.rmtree(data)
    old = _edit(export, tmp_path, lambda r: r.pop("row_digest"))
    assert _main(["results", "--import", old, "--allow-unverified"], capsys)[0] == 0
    rows = Store(data / "results.sqlite", read_only=True).rows()
    assert sorted("row_digest" in r for r in rows) == [False, True]
    _refused(["results", "--allow-unverified"], capsys, r"--allow-unverified is for --import FILE")


def test_a_row_digest_is_the_same_when_the_row_reproduces(data, capsys):
    code, _ = _main(RUN, capsys)
    first = Store(data / "results.sqlite", read_only=True).rows()[0]
    capsys.readouterr()
    assert cli.main([*RUN, "--no-store"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and first["row_digest"] == again["row_digest"] == row_digest(again)
    assert row_digest({**again, "return_mean": again["return_mean"] + 1e-9}) != again["row_digest"]


# --- 3. hostile import files are one line --------------------------------------------------------


def _gzip_truncated(p: Path, export: Path) -> None:
    p.write_bytes(gzip.compress(export.read_bytes())[:40])


def _line(obj: object):
    def write(p: Path, export: Path) -> None:
        p.write_text(json.dumps(obj) + "\n")
    return write


def _first_row(change):
    def write(p: Path, export: Path) -> None:
        e = json.loads(export.read_text().splitlines()[0])
        change(e)
        p.write_text(json.dumps(e) + "\n")
    return write


HOSTILE = [
    ("random-bytes", lambda p, e: p.write_bytes(bytes(range(256)) * 40), r"is not text \(byte 128 is not UTF-8\)"),
    ("truncated-gzip", _gzip_truncated, r"is gzip-compressed; decompress it first"),
    ("deep-100000", lambda p, e: p.write_text("[" * 100_000 + "]" * 100_000 + "\n"), r":1: .*nested deeper than 64"),
    ("deep-500", lambda p, e: p.write_text("[" * 500 + "]" * 500 + "\n"), r":1: .*nested deeper than 64"),
    ("deep-row", _first_row(lambda e: e["row"].update(x=json.loads("[" * 200 + "]" * 200))), r"nested deeper than 64"),
    ("not-json", lambda p, e: p.write_text("{'key': 1}\n"), r":1: not a row .*JSONDecodeError"),
    ("array-line", _line([1, 2]), r"the line must be an object, got an array"),
    ("key-int", _first_row(lambda e: e.update(key=5)), r"key must be a string, got an integer"),
    ("row-list", _first_row(lambda e: e.update(row=[])), r"row must be an object, got an array"),
    ("suites-string", _first_row(lambda e: e.update(suites="cli")), r"suites must be an array, got a string"),
    ("suite-label-dict", _first_row(lambda e: e.update(suites=[{}])), r"each suite label must be a string"),
    ("config-string", _first_row(lambda e: e["row"].update(config="x")), r"row.config must be an object"),
    ("seed-string", _first_row(lambda e: e["row"]["config"].update(seed="0")), r"row.config.seed must be an integer"),
    ("seed-bool", _first_row(lambda e: e["row"]["config"].update(seed=True)), r"row.config.seed must be an integer, got a b"),
    ("code-digest-null", _first_row(lambda e: e["row"].update(code_digest=None)), r"row.code_digest must be a string"),
    ("plugins-list", _first_row(lambda e: e["row"].update(plugins=[])), r"row.plugins must be an object or null"),
    ("directory", lambda p, e: p.mkdir(), r"export file .*: a directory"),
    ("missing", lambda p, e: None, r"export file .*: no such file"),
    ("fifo", lambda p, e: os.mkfifo(p), r"export file .* is a FIFO \(named pipe\), not a regular file"),
]


@pytest.mark.parametrize("case", HOSTILE, ids=[c[0] for c in HOSTILE])
def test_a_hostile_import_file_is_one_line_exit_2(case, export, data, tmp_path, capsys):
    _, write, pattern = case
    path = tmp_path / "in.jsonl"
    write(path, export)
    _refused(["results", "--import", path], capsys, pattern)
    assert not data.exists()


# --- 3b. hostile expert cards, and special files read by name ---------------------------------------


def _expert(tmp_path: Path) -> Path:
    d = tmp_path / "expert"
    shutil.copytree(ZOO / "CartPole-v1", d)
    return d


def _card(change):
    def write(d: Path) -> None:
        card = json.loads((d / "card.json").read_text())
        change(card)
        (d / "card.json").write_text(json.dumps(card))
    return write


CARDS = [
    ("deep-100000", lambda d: (d / "card.json").write_text("[" * 100_000 + "]" * 100_000), r"nested deeper than 64"),
    ("deep-in-field", _card(lambda c: c.update(notes=json.loads("[" * 100 + "]" * 100))), r"nested deeper than 64"),
    ("random-bytes", lambda d: (d / "card.json").write_bytes(bytes(range(256)) * 8), r"cannot read expert card"),
    ("array", lambda d: (d / "card.json").write_text("[]"), r"is not an alice-il-expert v1 card \(a JSON list\)"),
    ("network-list", _card(lambda c: c.update(network=[])), r"network must be a dict, got \[\]"),
    ("sizes-strings", _card(lambda c: c["network"].update(sizes=["4", "2"])), r"network.sizes must list"),
    ("layers-str", _card(lambda c: c["network"].update(n_layers="2")), r"network.n_layers must be an integer"),
    ("obs-norm-str", _card(lambda c: c.update(obs_norm="yes")), r"obs_norm must be null or"),
    ("id-int", _card(lambda c: c.update(id=3)), r"lacks \(or has non-string\) entries \['id'\]"),
    ("card-fifo", lambda d: ((d / "card.json").unlink(), os.mkfifo(d / "card.json")), r"expert card .* is a FIFO"),
]


@pytest.mark.parametrize("case", CARDS, ids=[c[0] for c in CARDS])
def test_a_hostile_card_is_one_line(case, data, tmp_path, capsys):
    _, write, pattern = case
    d = _expert(tmp_path)
    write(d)
    _refused(["expert", "info", "CartPole-v1", "--expert", d], capsys, pattern)


def test_fifo_weights_are_refused_without_hanging(tmp_path):
    """In a subprocess with a timeout: a regression would block on the FIFO (hashing the weights)."""
    d = _expert(tmp_path)
    (d / "weights.safetensors").unlink()
    os.mkfifo(d / "weights.safetensors")
    env = {**os.environ, "ALICE_IL_DATA": str(tmp_path / "data"),
           "PYTHONPATH": os.pathsep.join([str(Path(cli.__file__).parents[1]), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([sys.executable, "-m", "alice_il.cli", "expert", "info", "CartPole-v1", "--expert", str(d)],
                       capture_output=True, text=True, timeout=120, env=env)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "expert weights" in lines[0] and "is a FIFO (named pipe), not a regular file" in lines[0]


SPECIAL = [
    ("demos-info", ["demos", "info", "{fifo}"], r"demonstration file .* is a FIFO"),
    ("run-dataset", [*RUN[:4], "bc", "--dataset", "{fifo}"], r"dataset .* is a FIFO"),
    ("run-imitation", [*RUN[:4], "bc", "--dataset", "imitation:{fifo}"], r"imitation trajectory file .* is a FIFO"),
    ("suite", ["bench", "{fifo}.toml"], r"suite .*\.toml is a FIFO"),
    ("zip-expert", ["expert", "info", "CartPole-v1", "--expert", "{fifo}.zip", "--trust-pickle"], r"SB3 model .* is a FIFO"),
    ("store", ["results"], r"results store .*results.sqlite is a FIFO"),
    ("store-write", RUN, r"results store .*results.sqlite is a FIFO"),
]


@pytest.mark.parametrize("case", SPECIAL, ids=[c[0] for c in SPECIAL])
def test_a_fifo_read_by_name_is_refused_without_blocking(case, data, tmp_path, capsys):
    _, argv, pattern = case
    fifo = tmp_path / "f"
    data.mkdir()
    for p in (fifo, Path(f"{fifo}.toml"), Path(f"{fifo}.zip")):
        os.mkfifo(p)
    if case[0].startswith("store"):
        os.mkfifo(data / "results.sqlite")
    _refused([a.replace("{fifo}", str(fifo)) for a in argv], capsys, pattern)


# --- 4. nothing is written out of the data folder through a symlink -----------------------------------


LINKED = [
    ("reports-bench", "reports", ["bench", "{suite}", "--quiet", "--workers", "1"]),
    ("reports-report-only", "reports", ["bench", "{suite}", "--report-only"]),
    ("demos-run", "demos", [*RUN[:4], "bc", "--demos", "2", "--steps", "20", "--eval-episodes", "1"]),
    ("demos-collect", "demos", ["demos", "collect", "--env", "CartPole-v1", "--n", "1", "--out", "{data}/demos/x.npz"]),
    ("experts-train", "experts", ["expert", "train", "CartPole-v1"]),
    ("minari-export", "minari", ["demos", "export", "{npz}", "--format", "minari", "--id", "me/cart-v0"]),
    ("store-run", "results.sqlite", RUN),
    ("store-import", "results.sqlite", ["results", "--import", "{export}"]),
]


@pytest.mark.parametrize("case", LINKED, ids=[c[0] for c in LINKED])
def test_a_symlink_out_of_the_data_folder_is_refused_and_nothing_is_written_there(case, data, tmp_path, export, capsys):
    import re

    _, entry, argv = case
    outside = tmp_path / "outside"
    outside.mkdir()
    data.mkdir()
    target = outside / "store.sqlite" if entry == "results.sqlite" else outside
    (data / entry).symlink_to(target)
    (tmp_path / "t.toml").write_text(SUITE)
    (tmp_path / "d.npz").write_bytes(b"")
    fills = {"{suite}": tmp_path / "t.toml", "{data}": data, "{export}": export, "{npz}": tmp_path / "d.npz"}
    for k, v in fills.items():
        argv = [a.replace(k, str(v)) for a in argv]
    line = _refused(argv, capsys, rf"{re.escape(str(data / entry))} is a symlink to {re.escape(str(target))}, outside the data folder")
    assert "replace the symlink" in line
    assert _tree(outside) == []


def test_inside_data_accepts_links_within_and_paths_elsewhere(data, tmp_path, monkeypatch):
    (data / "real").mkdir(parents=True)
    (data / "reports").symlink_to(data / "real")
    atomic_write_text(data / "reports" / "x" / "report.md", "ok")  # a link that stays inside is fine
    assert (data / "real" / "x" / "report.md").read_text() == "ok"
    assert inside_data(tmp_path / "elsewhere" / "f") == tmp_path / "elsewhere" / "f"  # an explicit --out
    (data / "demos").symlink_to(tmp_path)
    with pytest.raises(ConfigError, match="is a symlink to .*, outside the data folder"):
        atomic_write_text(data / "demos" / "y.npz", "no")
    assert not (tmp_path / "y.npz").exists()
    linked = tmp_path / "link-to-data"
    linked.symlink_to(data)  # ALICE_IL_DATA may itself be a symlink to a real folder
    monkeypatch.setenv("ALICE_IL_DATA", str(linked))
    assert inside_data(linked / "real" / "z") == linked / "real" / "z"
    with pytest.raises(ConfigError, match="outside the data folder"):
        inside_data(linked / "demos" / "z")


LOOPS = [("results", ["results"]), ("run", RUN), ("import", ["results", "--import", "{export}"]),
         ("bench", ["bench", "{suite}", "--quiet"]), ("collect", ["demos", "collect", "--env", "CartPole-v1",
                                                                  "--out", "{tmp}/x.npz"])]


@pytest.mark.parametrize("case", LOOPS, ids=[c[0] for c in LOOPS])
def test_an_alice_il_data_symlink_loop_is_one_line(case, tmp_path, export, monkeypatch, capsys):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "a"))
    (tmp_path / "t.toml").write_text(SUITE)
    argv = [a.replace("{export}", str(export)).replace("{suite}", str(tmp_path / "t.toml")).replace("{tmp}", str(tmp_path))
            for a in case[1]]
    _refused(argv, capsys, r"\$ALICE_IL_DATA .*/a is a symlink loop .*; set ALICE_IL_DATA to a real folder")
    assert not (tmp_path / "x.npz").exists()


def test_an_empty_store_file_reads_as_no_rows_and_becomes_a_store_on_the_first_write(data, capsys):
    data.mkdir()
    (data / "results.sqlite").write_bytes(b"")
    code, lines = _main(["results"], capsys)
    assert code == 0 and lines == ["0 of 0 rows"], lines
    assert (data / "results.sqlite").read_bytes() == b""  # the read wrote nothing
    assert _main(RUN, capsys)[0] == 0
    assert len(Store(data / "results.sqlite", read_only=True).rows()) == 1


@pytest.mark.parametrize("side", ["-journal", "-wal", "-shm"])
def test_a_fifo_beside_the_store_is_refused_without_hanging(side, data, capsys):
    assert _main(RUN, capsys)[0] == 0
    os.mkfifo(data / f"results.sqlite{side}")
    for argv in (["results"], RUN):
        _refused(argv, capsys, rf"results store file .*results\.sqlite{side} is a FIFO")


def _forged(export: Path, tmp_path: Path, **config: object) -> Path:
    """The first exported row with ``config`` changed, its key and content hash recomputed (a
    forger can recompute both: the config itself must be one a run could make)."""
    from alice_il.experiments.runner import row_key

    line = json.loads(export.read_text().splitlines()[0])
    row = line["row"]
    row["config"].update(config)
    row.update({k: v for k, v in config.items() if k in ("seed",)})
    line["key"] = row_key(row["config"], row["code_digest"], row.get("expert_digest"), row.get("plugins"))
    row["row_digest"] = row_digest(row)
    out = tmp_path / "forged.jsonl"
    out.write_text(json.dumps(line) + "\n")
    return out


@pytest.mark.parametrize("config, pattern", [
    ({"seed": -1}, r"config\.seed .*got -1"),
    ({"seed": 2**70}, r"config\.seed .*got 1180591620717411303424"),
    ({"steps": "many"}, r"config\.steps must be an integer, got 'many'"),
    ({"nosuchfield": 1}, r"unknown key 'nosuchfield' in config"),
    ({"lr": -1.0}, r"config\.lr"),
], ids=["seed-negative", "seed-2pow70", "steps-string", "unknown-field", "lr-negative"])
def test_an_imported_row_whose_config_no_run_could_make_is_refused(config, pattern, data, tmp_path, export, capsys):
    _refused(["results", "--import", _forged(export, tmp_path, **config)], capsys,
             rf"forged\.jsonl:1: row \w+: its {pattern}.*no run makes such a row")
    assert not (data / "results.sqlite").exists()


@pytest.mark.parametrize("field, value, pattern", [
    ("env", "Acrobot-v1", r"its env 'Acrobot-v1' is not its config's"),
    ("return_mean", "high", r"its return_mean is 'high', not a number"),
], ids=["env-not-its-configs", "metric-not-a-number"])
def test_an_imported_row_whose_fields_are_not_a_runs_is_refused(field, value, pattern, data, tmp_path, export, capsys):
    """Key and content hash recomputed, as a forger can: the row's own fields must still be a run's."""
    line = json.loads(export.read_text().splitlines()[0])
    line["row"][field] = value
    line["row"]["row_digest"] = row_digest(line["row"])
    (tmp_path / "edited.jsonl").write_text(json.dumps(line) + "\n")
    _refused(["results", "--import", tmp_path / "edited.jsonl"], capsys, pattern)


@pytest.mark.parametrize("field, value", [("config", 3), ("seed", "zero"), ("env", None), ("algo", [1])])
def test_a_stored_row_of_the_wrong_shape_is_one_line(field, value, data, capsys):
    assert _main(RUN, capsys)[0] == 0
    with sqlite3.connect(data / "results.sqlite") as db:
        row = json.loads(db.execute("SELECT row FROM results").fetchone()[0])
        row[field] = value
        db.execute("UPDATE results SET row = ?", (json.dumps(row),))
    db.close()
    for argv in (["results"], ["results", "--csv"], ["results", "--json"]):
        _refused(argv, capsys, rf"row \w+ has {field} = ")


def test_a_claim_with_a_heartbeat_from_the_future_is_taken_over(data, tmp_path, capsys):
    """A hand-made claim (pid 1 of this host, heartbeat a day ahead) does not block a suite forever."""
    import socket
    import time

    (tmp_path / "t.toml").write_text(SUITE)
    assert _main(["bench", tmp_path / "t.toml", "--report-only"], capsys)[0] == 2  # no rows yet, no store made
    assert _main(RUN, capsys)[0] == 0  # the store exists
    from alice_il.experiments import bench, runner

    suite = bench.load_suite(str(tmp_path / "t.toml"))
    keys = runner.cell_keys(suite.cells[0], suite.seeds)
    job = bench._Cell(suite.cells[0], keys).job_id(tuple(suite.seeds))
    with sqlite3.connect(data / "results.sqlite") as db:
        db.execute("INSERT INTO claims VALUES (?, 1, ?, ?)", (job, socket.gethostname(), time.time() + 86_400))
    db.close()
    code, lines = _main(["bench", tmp_path / "t.toml", "--quiet", "--out", tmp_path / "rep"], capsys, seconds=120)
    assert code == 0, lines


def test_a_symlinked_journal_is_refused_and_nothing_is_written_through_it(data, tmp_path, capsys):
    assert _main(RUN, capsys)[0] == 0
    outside = tmp_path / "outside"
    (data / "results.sqlite-journal").symlink_to(outside)  # dangling: SQLite would create it out there
    for argv in (["results"], RUN):
        _refused(argv, capsys, r"results store file .*results\.sqlite-journal is a symbolic link")
    assert not outside.exists()



def test_a_locked_store_says_so(data, monkeypatch, capsys):
    import sqlite3 as sq

    from alice_il.experiments import validate

    assert _main(RUN, capsys)[0] == 0

    class Locked:
        def __init__(self, *a, **k):
            raise sq.OperationalError("database is locked")

    monkeypatch.setattr(validate, "Store", Locked)
    with pytest.raises(ConfigError, match=r"is locked by another process .* wait for it to finish"):
        validate.open_store()
