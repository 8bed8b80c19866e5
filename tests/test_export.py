"""Rows move between stores with `alice-il results --export / --import`: an imported row is the same
row (same key, so bench finds it and recomputes nothing), and a file whose key does not match its
row's config, code and expert is refused before anything is written."""

import json
from dataclasses import replace

import pytest

from alice_il import cli
from alice_il.algorithms import api
from alice_il.experiments.store import Store, default_path

SUITE = ('description = "tiny"\nseeds = 2\n[defaults]\ndemos = 4\nsteps = 200\neval_episodes = 2\nheldout = 2\n'
         '[[grid]]\nenv = "CartPole-v1"\nalgo = ["expert", "bc"]\n')


def _canon(rows):
    return sorted(json.dumps(r, sort_keys=True) for r in rows)


def test_exported_rows_import_into_another_store_and_are_reused(tmp_path, capsys, monkeypatch):
    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE)
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "a"))
    assert cli.main(["bench", str(suite), "--out", str(tmp_path / "out-a"), "--quiet", "--workers", "1"]) == 0
    rows_a = Store(default_path()).rows("tiny")
    assert len(rows_a) == 4
    assert cli.main(["results", "--suite", "tiny", "--export", str(tmp_path / "rows.jsonl")]) == 0
    assert cli.main(["results", "--suite", "tiny", "--where", "algo=bc", "--export", str(tmp_path / "bc.jsonl")]) == 0
    assert len((tmp_path / "bc.jsonl").read_text().splitlines()) == 2

    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "b"))
    assert cli.main(["results", "--import", str(tmp_path / "rows.jsonl")]) == 0
    assert "imported 4 new rows of 4" in capsys.readouterr().err
    assert cli.main(["results", "--import", str(tmp_path / "rows.jsonl")]) == 0  # again: nothing new
    assert "imported 0 new rows of 4" in capsys.readouterr().err
    assert _canon(Store(default_path()).rows("tiny")) == _canon(rows_a)

    def boom(task, cfg):
        raise AssertionError("an imported row was recomputed")

    api.load_builtin()
    monkeypatch.setitem(api.REGISTRY, "bc", replace(api.REGISTRY["bc"], train=boom))
    assert cli.main(["bench", str(suite), "--out", str(tmp_path / "out-b"), "--quiet", "--workers", "1"]) == 0
    capsys.readouterr()


def test_an_edited_row_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE.replace('["expert", "bc"]', '"bc"'))
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "a"))
    assert cli.main(["bench", str(suite), "--out", str(tmp_path / "out"), "--quiet", "--workers", "1"]) == 0
    path = tmp_path / "rows.jsonl"
    assert cli.main(["results", "--export", str(path)]) == 0
    lines = path.read_text().splitlines()
    edited = json.loads(lines[1])
    edited["row"]["config"]["steps"] = 100_000  # claims a config that did not make it
    path.write_text(lines[0] + "\n" + json.dumps(edited) + "\n")

    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "b"))
    capsys.readouterr()
    assert cli.main(["results", "--import", str(path)]) == 2
    err = capsys.readouterr().err
    assert "rows.jsonl:2: key" in err and "does not match its row" in err
    assert Store(default_path()).rows() == []  # the good first line was not written either
    path.write_text("not json\n")
    assert cli.main(["results", "--import", str(path)]) == 2
    assert "rows.jsonl:1: not a row of `alice-il results --export`" in capsys.readouterr().err
    assert cli.main(["results", "--import", str(tmp_path / "missing.jsonl")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_committed_resume_files_are_valid_exports():
    """Every file under resume/ imports: each line's key is the key its row gives."""
    from pathlib import Path

    from alice_il.experiments.store import read_export

    files = sorted((Path(__file__).parent.parent / "resume").glob("*.jsonl"))
    if not files:
        pytest.skip("no resume file is committed (none of the long suites is in progress)")
    for f in files:
        entries = read_export(f)
        assert entries and all(row["config"]["seed"] == row["seed"] for _, row, _ in entries), f
