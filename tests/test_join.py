"""Joining the benchmark: ``alice-il bench SUITE --algo PLUGIN`` computes only the plug-in's cells and
reports them beside the suite's shipped reference rows; stale shipped rows are named and compared
only with ``--reuse-stale``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from alice_il import cli
from alice_il.experiments.runner import row_key
from alice_il.experiments.store import Store, export_rows, row_digest

ROOT = Path(__file__).resolve().parents[1]
SUITE = """kind = "study"
description = "two settings x two baselines, for the join test"
seeds = 2

[defaults]
env = "CartPole-v1"
demos = 2
steps = 50
eval_episodes = 2
heldout = 1
hidden = [8]

[[grid]]
algo = ["bc", "bc-h"]

[[grid]]
preset = "cartpole/hard"
algo = ["bc", "bc-h"]
"""


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The suite ``jointest`` computed once and exported: the shipped rows of this module's tests."""
    root = tmp_path_factory.mktemp("join")
    suite = root / "jointest" / "suite.toml"
    suite.parent.mkdir()
    suite.write_text(SUITE)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ALICE_IL_DATA", str(root / "made"))
        assert cli.main(["bench", str(suite), "--workers", "1", "--quiet"]) == 0
    store = Store(root / "made" / "results.sqlite", read_only=True)
    assert export_rows(store.entries("jointest"), root / "jointest.jsonl") == 8
    store.close()
    return root


@pytest.fixture()
def shipped(made: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Path:
    """The shipped rows in a results folder of this test's own, a fresh data folder, and the
    README's plug-in importable (by the workers too)."""
    results = tmp_path / "results"
    results.mkdir()
    (results / "jointest.jsonl").write_text((made / "jointest.jsonl").read_text())
    code = re.search(r"```python\n# my_knn.py\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert code
    (tmp_path / "my_knn.py").write_text(code.group(1))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    monkeypatch.setenv("ALICE_IL_RESULTS", str(results))
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "joiner"))
    capsys.readouterr()
    return made / "jointest" / "suite.toml"


def test_a_plugin_joins_computing_only_its_own_cells(shipped: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["bench", str(shipped), "--algo", "my_knn:train", "--workers", "1", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "8 shipped reference rows" in err
    assert "computing 4 rows in 2 cells (my_knn:train); the other 4 cells come from the stored rows" in err
    store = Store(tmp_path / "joiner" / "results.sqlite", read_only=True)
    rows = store.rows("jointest")
    store.close()
    assert sorted((r["algo"], r["preset"] or "-", r["seed"]) for r in rows if r["algo"] == "my_knn:train") == [
        ("my_knn:train", p, s) for p in ("-", "cartpole/hard") for s in (0, 1)]
    report = (tmp_path / "joiner" / "reports" / "jointest" / "report.md").read_text()
    table = report.split("## Results per configuration", 1)[1].split("\n## ", 1)[0]
    for algo in ("bc", "bc-h", "knn"):  # the plug-in by its registered name
        assert sum(f"| {algo} |" in line for line in table.splitlines()) == 2, algo  # both settings


def test_stale_shipped_rows_are_named_and_compared_only_when_asked(shipped: Path, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = Path(str(tmp_path / "results" / "jointest.jsonl"))
    lines = []
    for line in path.read_text().splitlines():  # as if another version of the code had made them
        e = json.loads(line)
        e["row"]["code_digest"] = "0123456789abcdef"
        e["row"]["row_digest"] = row_digest(e["row"])
        e["key"] = row_key(e["row"]["config"], "0123456789abcdef", e["row"]["expert_digest"])
        lines.append(json.dumps(e))
    path.write_text("\n".join(lines) + "\n")
    assert cli.main(["bench", str(shipped), "--algo", "my_knn:train", "--workers", "1", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "8 shipped rows were made by other code or another expert and are not compared" in err
    assert "computing 4 rows in 2 cells" in err
    report = (tmp_path / "joiner" / "reports" / "jointest" / "report.md").read_text()
    assert "| bc |" not in report.split("## Results per configuration", 1)[1].split("\n## ", 1)[0]
    assert cli.main(["bench", str(shipped), "--algo", "my_knn:train", "--reuse-stale", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "compared as stale rows" in err and "computing 0 rows" in err
    report = (tmp_path / "joiner" / "reports" / "jointest" / "report.md").read_text()
    assert "| bc |" in report and "stale" in report


def test_join_refuses_a_suite_without_shipped_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("ALICE_IL_RESULTS", str(tmp_path / "empty"))
    assert cli.main(["bench", "quick", "--algo", "bc", "--quiet"]) == 2
    assert "no shipped reference rows of suite 'quick'" in capsys.readouterr().err
