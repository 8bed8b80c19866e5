"""Compute a suite's reference rows across sessions: resume, run for at most MINUTES, keep what finished.

    python tools/ship_rows.py SUITE --minutes 140            # one session's share of SUITE
    python tools/ship_rows.py SUITE --minutes 140 --ship     # and, once no row is missing, ship it

A step: empty the data folder's cache of fits (a row's ``wall_s`` is then its cost in this run,
with fits shared between this run's cells only); import ``resume/<SUITE>.rows.jsonl`` (if any) into
the store of ``$ALICE_IL_DATA``; run
``alice-il bench SUITE`` in its own process group until it finishes or MINUTES pass (then the group
is stopped: the store keeps every job that finished, since bench commits each job's rows as it
ends); export the suite's current rows (``results --suite SUITE --current``) back to the resume
file (its earlier lines kept as they were and where they were, the step's new rows after them, so
that the file's diff between sessions is the step's rows); and print how many of the suite's
cells × seeds are still missing (``bench --report-only``).
Commit the resume file between sessions (resume/README.md). With ``--ship`` and nothing missing,
the rows go to ``results/v<major.minor>/SUITE.jsonl`` and the resume file is removed; then run
``tools/gen_docs.py`` and ``make release-check``. Rows record the machine that made them
(``platform``); a suite is best made on one machine type (docs/reference/rows.md).

``--seeds-per-job 1`` makes every job one seed (bench's flag; the rows are the same) and
``--last-start M`` starts no job after M minutes (bench ``--start-by``), so that the jobs still
running when ``--minutes`` pass, and lost, are few: for a suite of long jobs (MuJoCo) set it to
``--minutes`` minus about one seed's time.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "alice_il.cli"]


def _run(args: list[str], timeout: float | None = None) -> int:
    """Run the CLI with ``args`` in a new process group; stop the group after ``timeout`` seconds."""
    proc = subprocess.Popen([*CLI, *args], cwd=ROOT, start_new_session=True)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        print(f"ship_rows: {timeout / 60:.1f} minutes passed; stopping bench (finished jobs are stored)", file=sys.stderr)
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        return -1


def _missing(suite: str, extra: list[str]) -> int | None:
    """Cells × seeds of ``suite`` without a current row: the partial report's "cell: k/n seeds" lines
    (``bench --report-only --full``); None when the report could not be written."""
    out = subprocess.run([*CLI, "bench", suite, "--report-only", "--full", "--quiet", *extra], cwd=ROOT,
                         capture_output=True, text=True)
    if out.returncode == 2 and "no stored rows of suite" in out.stderr:
        print(f"ship_rows: no row of {suite} is stored yet", file=sys.stderr)
        return None
    if out.returncode not in (0, 1):
        print(out.stderr.strip()[-2000:], file=sys.stderr)
        return None
    counts = re.findall(r"^- .*: (\d+)/(\d+) seeds$", out.stdout, flags=re.M)
    return sum(int(n) - int(k) for k, n in counts)


def _fresh_fit_cache() -> None:
    """Empty the data folder's cache of fits, so that a row's ``wall_s`` is what its cell costs in
    this run of the suite: a fit another cell of the same run made is read (the suite computes it
    once), but never one left by an earlier run of the same cells, which would make a recomputed
    row look free."""
    from alice_il.experiments.provenance import FIT_CACHE
    from alice_il.utils import data_root

    shutil.rmtree(data_root() / FIT_CACHE, ignore_errors=True)


def _ship(resume: Path, target: Path, name: str) -> None:
    """Move the suite's export to the release folder, each row labelled with the suite alone (a row
    computed by a study-local part of the suite also carries that part's label in the store)."""
    import json

    from alice_il.utils import atomic_write_text

    rows = [json.loads(line) for line in resume.read_text().splitlines() if line.strip()]
    atomic_write_text(target, "".join(json.dumps({**r, "suites": [name]}) + "\n" for r in rows))
    resume.unlink()


def _keep_order(resume: Path, before: list[str]) -> None:
    """Rewrite the fresh export ``resume`` so that every row the file held before the step keeps its
    line as it was, in its old place, where the export has the same row with the same suite labels
    (in any order); the other rows follow in export order. Between sessions the file's git diff is
    then the step's rows alone. A row of the old file that the export no longer has (stale under
    the installed code) is dropped."""
    import json

    from alice_il.utils import atomic_write_text

    if not before or not resume.exists():
        return

    def same(a: dict, b: dict) -> bool:
        return a["row"] == b["row"] and sorted(a.get("suites", [])) == sorted(b.get("suites", []))

    fresh = {}
    for line in resume.read_text().splitlines(keepends=True):
        if line.strip():
            fresh[json.loads(line)["key"]] = line
    kept = {}
    for line in before:
        old = json.loads(line)
        new = fresh.get(old["key"])
        if new is not None and same(old, json.loads(new)):
            kept[old["key"]] = line if line.endswith("\n") else line + "\n"
    atomic_write_text(resume, "".join([*kept.values(), *(line for k, line in fresh.items() if k not in kept)]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("suite", help="a built-in suite name (e.g. regimes, regimes-confirm, regimes-mujoco) or a .toml file")
    ap.add_argument("--minutes", type=float, default=140.0, help="stop bench after this many minutes (default 140)")
    ap.add_argument("--workers", type=int, default=None, help="bench --workers (default: one per core)")
    ap.add_argument("--seeds-per-job", type=int, default=None, metavar="K",
                    help="bench --seeds-per-job (e.g. 1, so that no job is longer than one seed)")
    ap.add_argument("--last-start", type=float, default=None, metavar="MINUTES",
                    help="bench --start-by: no job starts after this many minutes, so the jobs running at "
                         "--minutes are few (set it --minutes minus about the longest job)")
    ap.add_argument("--ship", action="store_true", help="when no row is missing, write results/v<x.y>/SUITE.jsonl")
    a = ap.parse_args()
    if a.minutes <= 0:
        print(f"--minutes {a.minutes}: must be > 0 (the session's share of the suite, e.g. 140)")
        return 2
    if a.last_start is not None and not 0 < a.last_start <= a.minutes:
        print(f"--last-start {a.last_start}: must be > 0 and at most --minutes {a.minutes} (e.g. --minutes minus the longest job)")
        return 2
    name = Path(a.suite).stem if a.suite.endswith(".toml") else a.suite
    if not re.fullmatch(r"[a-z0-9][a-z0-9-]*", name):
        print(f"suite {a.suite!r}: not a suite name or .toml file (alice-il bench --list)")
        return 2
    resume = ROOT / "resume" / f"{name}.rows.jsonl"
    _fresh_fit_cache()
    before = [line for line in resume.read_text().splitlines(keepends=True) if line.strip()] if resume.exists() else []
    if resume.exists():
        _run(["results", "--import", str(resume)])
    extra = ["--workers", str(a.workers)] if a.workers else []
    t0 = time.monotonic()
    split = ["--seeds-per-job", str(a.seeds_per_job)] if a.seeds_per_job else []
    last = ["--start-by", f"{a.last_start:g}"] if a.last_start else []
    rc = _run(["bench", a.suite, "--quiet", *extra, *split, *last], timeout=a.minutes * 60)
    print(f"ship_rows: bench exited {rc} after {(time.monotonic() - t0) / 60:.1f} min", file=sys.stderr)
    _run(["results", "--suite", name, "--current", "--export", str(resume)])
    _keep_order(resume, before)
    missing = _missing(a.suite, extra)
    print(f"ship_rows: {name}: {'unknown' if missing is None else missing} rows missing; resume file {resume}")
    if a.ship and missing == 0:
        from alice_il.experiments.shipped import release_folder

        target = release_folder(ROOT) / f"{name}.jsonl"
        target.parent.mkdir(parents=True, exist_ok=True)  # the first suite of a release
        _ship(resume, target, name)
        print(f"ship_rows: shipped {target}; now run tools/gen_docs.py and make release-check")
    return 0 if rc in (0, 3) else 1  # 3: --last-start passed, the missing rows are the next step's


if __name__ == "__main__":
    sys.exit(main())
