"""tools/ship_rows.py, the script that computes the reference rows across sessions: a step exports the
suite's rows to its resume file, a later step imports them and computes nothing again, a complete
suite ships to the release folder, and a stale cache of fits is emptied first (a recomputed row
records its own cost)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SUITE = '''kind = "benchmark"
description = "BC on CartPole at a tiny budget (the ship_rows test)."
seeds = 2

[defaults]
demos = 2
hidden = [8]
steps = 50
eval_episodes = 2
heldout = 1

[[grid]]
env = "CartPole-v1"
algo = "bc"
'''


def _ship(root: Path, data: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "ALICE_IL_DATA": str(data)}
    return subprocess.run([sys.executable, str(root / "tools" / "ship_rows.py"), str(root / "tiny.toml"), *args],
                          cwd=root, env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture
def checkout(tmp_path: Path) -> Path:
    """A stand-in for the repository: the script (its folder decides where resume/ and results/ are)."""
    (tmp_path / "tools").mkdir()
    shutil.copy(ROOT / "tools" / "ship_rows.py", tmp_path / "tools" / "ship_rows.py")
    (tmp_path / "resume").mkdir()
    (tmp_path / "tiny.toml").write_text(SUITE)
    return tmp_path


def test_a_step_exports_resumes_and_ships(checkout: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    stale_fit = data / "cache" / "fits" / "00" / "left-by-a-stopped-job"
    stale_fit.parent.mkdir(parents=True)
    stale_fit.write_text("{}")
    first = _ship(checkout, data, "--minutes", "10", "--seeds-per-job", "1", "--last-start", "9")
    assert first.returncode == 0, first.stderr[-2000:]
    assert not stale_fit.exists()  # emptied before the step
    resume = checkout / "resume" / "tiny.rows.jsonl"
    rows = [json.loads(line) for line in resume.read_text().splitlines()]
    assert len(rows) == 2 and "tiny: 0 rows missing" in first.stdout + first.stderr
    assert not (checkout / "results").exists()  # no --ship: nothing shipped

    # as if a study-local part of the suite had made them: its label comes along in the resume file
    resume.write_text("".join(json.dumps({**r, "suites": ["tiny-part"]}) + "\n" for r in rows))
    fresh = tmp_path / "fresh-data"  # another session: the data folder is gone, the resume file is not
    second = _ship(checkout, fresh, "--minutes", "10", "--ship")
    assert second.returncode == 0, second.stderr[-2000:]
    assert "imported 2 new rows of 2" in second.stdout + second.stderr
    shipped = next((checkout / "results").glob("v*/tiny.jsonl"))
    assert not resume.exists()
    lines = [json.loads(line) for line in shipped.read_text().splitlines()]
    assert {r["key"] for r in lines} == {r["key"] for r in rows}  # the same rows, none recomputed
    assert all(r["suites"] == ["tiny"] for r in lines)  # shipped under the suite's name alone


def test_a_step_keeps_the_resume_files_lines_and_appends_its_new_rows(checkout: Path, tmp_path: Path) -> None:
    first = _ship(checkout, tmp_path / "data", "--minutes", "10")
    assert first.returncode == 0, first.stderr[-2000:]
    resume = checkout / "resume" / "tiny.rows.jsonl"
    a, b = resume.read_text().splitlines(keepends=True)
    # another session: one row kept, its labels in another order (as a part's row), the other to compute
    b = json.dumps({**json.loads(b), "suites": ["tiny-part", "tiny"]}) + "\n"
    resume.write_text(b)
    second = _ship(checkout, tmp_path / "fresh-data", "--minutes", "10")
    assert second.returncode == 0, second.stderr[-2000:]
    lines = resume.read_text().splitlines(keepends=True)
    assert len(lines) == 2 and lines[0] == b  # the old line as it was (not re-serialised), in its place
    assert json.loads(lines[1])["key"] == json.loads(a)["key"]  # the step's row after it


def test_bad_minutes_are_refused_before_any_work(checkout: Path, tmp_path: Path) -> None:
    out = _ship(checkout, tmp_path / "data", "--minutes", "0")
    assert out.returncode == 2 and "--minutes 0.0: must be > 0" in out.stdout
    out = _ship(checkout, tmp_path / "data", "--minutes", "10", "--last-start", "20")
    assert out.returncode == 2 and "--last-start 20.0: must be > 0 and at most --minutes 10.0" in out.stdout
    assert not (tmp_path / "data").exists()


def test_a_step_whose_last_start_passes_keeps_the_missing_rows_for_the_next(checkout: Path, tmp_path: Path) -> None:
    """--last-start passed before the first job (bench exits 3): nothing is lost, the step ends
    normally, and the next step computes the rows."""
    data = tmp_path / "data"
    first = _ship(checkout, data, "--minutes", "10", "--last-start", "0.0001")
    assert first.returncode == 0, first.stderr[-2000:]
    assert "1 of 1 jobs not started" in first.stderr and "no row of" in first.stderr, first.stderr[-2000:]
    second = _ship(checkout, data, "--minutes", "10")
    assert second.returncode == 0 and "tiny: 0 rows missing" in second.stdout, second.stderr[-2000:]
