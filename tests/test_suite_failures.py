"""A plug-in fails in one line; a suite survives its failed cells; workers die, the suite does not.

Each plug-in below is a module written to ``tmp_path`` for one class of failure. It misbehaves
until its marker file (in ``$SUITE_TEST_DIR``) exists, then trains BC, so a retry can
succeed. Budgets are tiny (CartPole, 2 demonstrations, 50 steps, 2 evaluation episodes).
"""

from __future__ import annotations

import sqlite3
import textwrap
import uuid
from pathlib import Path

import pytest

from alice_il import cli
from alice_il.experiments.store import Store

PLUGIN = '''
import os, signal, sys, time
from dataclasses import dataclass
from pathlib import Path
from alice_il.algorithms import bc
from alice_il.algorithms.api import NoConfig, Trained, TrainResult, algorithm

MARKER = Path(os.environ["SUITE_TEST_DIR"]) / {marker!r}
{top}

@dataclass(frozen=True)
class Config:
    def check(self):
        {check}

@algorithm("plug", config=Config, register=False)
def train(task, cfg):
    good = TrainResult([Trained(p) for p in bc.train(task, NoConfig()).policies])
    if MARKER.exists():
        return good
    {body}
'''

#: failure class -> (plug-in body, what its one line says)
FAILURES = {
    "raises": ("raise RuntimeError('boom in the plug-in')", "train failed: RuntimeError: boom in the plug-in (at "),
    "returns-none": ("return None", "train returned None, not a TrainResult"),
    "not-a-policy": ("return TrainResult([Trained('a string') for _ in task.members])",
                     "policy of seed 0 is a str, not a Policy"),
    "policy-count": ("return TrainResult(good.members + good.members[:1])", "policies for"),
    "non-json-info": ("return TrainResult([Trained(t.policy, {'bad': object()}) for t in good.members])",
                      "row info 'bad' of seed 0 is an object, not JSON"),
    "sys-exit": ("sys.exit(0)", "train failed: called sys.exit(0) (at "),
    "act-raises": ("class P:\n        history = 0\n\n        def act(self, obs, prev, t):\n"
                   "            raise ValueError('no action')\n    return TrainResult([Trained(P()) for _ in task.members])",
                   "evaluation failed: ValueError: no action (at "),
}
#: refused before any work: (module top level, check() body, what the one line says)
REFUSALS = {
    "import-error": ("raise ImportError('no such dependency')", "pass", "importing the plug-in failed: ImportError"),
    "import-exit": ("sys.exit(3)", "pass", "importing the plug-in failed: called sys.exit(3)"),
    "check-raises": ("", "raise KeyError('oops')", "Config.check() failed: KeyError: 'oops'"),
}
FAST = ["--demos", "2", "--steps", "50", "--eval-episodes", "2", "--set", "heldout=1"]


@pytest.fixture
def plug(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """``plug(body, top=..., check=..., marker=...)`` -> the ``module:train`` of a new plug-in module
    that runs ``body`` until ``tmp_path / marker`` exists."""
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("SUITE_TEST_DIR", str(tmp_path))
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers get this process's sys.path

    def make(body: str, top: str = "", check: str = "pass", marker: str = "marker") -> str:
        name = f"plug_{uuid.uuid4().hex[:10]}"
        (tmp_path / f"{name}.py").write_text(PLUGIN.format(top=top, check=check, body=body, marker=marker))
        return f"{name}:train"

    return make


def _suite(tmp_path: Path, algos: list[str], extra: str = "") -> Path:
    path = tmp_path / "plugs.toml"
    path.write_text(textwrap.dedent(f'''\
        description = "plug-ins that fail"
        seeds = 2
        {extra}
        [defaults]
        demos = 2
        steps = 50
        eval_episodes = 2
        heldout = 1
        [[grid]]
        env = "CartPole-v1"
        algo = {algos!r}
        ''').replace("'", '"'))
    return path


def _bench(suite: Path, *args: str) -> int:
    return cli.main(["bench", str(suite), "--out", str(suite.parent / "out"), "--quiet", *args])


def _errors(err: str) -> list[str]:
    assert "Traceback" not in err, err
    return [line for line in err.splitlines() if line.startswith("error: ")]


def _children() -> dict[int, str]:
    """This process's child processes (pid -> state) but multiprocessing's resource tracker."""
    import os

    out = {}
    for d in Path("/proc").iterdir():
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes()
        except (OSError, ValueError):
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if d.name.isdigit() and int(fields[1]) == os.getpid() and b"resource_tracker" not in cmd:
            out[int(d.name)] = fields[0]
    return out


@pytest.mark.parametrize("kind", FAILURES)
def test_a_failing_plugin_run_is_one_line_and_exit_1(kind: str, plug, capsys: pytest.CaptureFixture[str]) -> None:
    body, says = FAILURES[kind]
    algo = plug(body)
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", algo, *FAST, "--json"]) == 1
    captured = capsys.readouterr()
    errors = _errors(captured.err)
    assert len(errors) == 1 and captured.out == "", captured
    assert f"CartPole-v1 {algo} demos=2 seed 0: " in errors[0] and says in errors[0], errors
    assert Store().rows() == []


@pytest.mark.parametrize("kind", FAILURES)
def test_a_failed_cell_is_recorded_the_others_stored_and_retry_failed_reruns_it(
        kind: str, plug, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body, says = FAILURES[kind]
    algo = plug(body)
    suite = _suite(tmp_path, [algo, "expert"])  # the failing cell first: the next one still runs
    assert _bench(suite, "--workers", "1") == 1
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 2 and "1 of 2 jobs failed" in errors[0] and "--retry-failed" in errors[0], errors
    assert f"CartPole-v1 {algo} demos=2 seeds 0-1: " in errors[1] and says in errors[1], errors
    store = Store()
    assert sorted((r["algo"], r["seed"]) for r in store.rows("plugs")) == [("expert", 0), ("expert", 1)]
    recorded = store.failures("plugs")
    assert len(recorded) == 2 and {e for e, _ in recorded.values()} == {errors[1][len("error: "):]}  # both seeds
    assert "1 jobs failed" in (tmp_path / "out" / "report.md").read_text()
    assert errors[1][len("error: "):] in (tmp_path / "out" / "failures.txt").read_text()

    (tmp_path / "marker").touch()  # the plug-in is fixed
    assert _bench(suite, "--retry-failed", "--workers", "1") == 0
    assert _errors(capsys.readouterr().err) == []
    assert sorted((r["algo"], r["seed"]) for r in store.rows("plugs")) == sorted([(algo, 0), (algo, 1), ("expert", 0),
                                                                                 ("expert", 1)])
    assert store.failures("plugs") == {} and "jobs failed" not in (tmp_path / "out" / "report.md").read_text()
    assert not (tmp_path / "out" / "failures.txt").exists()
    store.close()


@pytest.mark.parametrize("kind", REFUSALS)
def test_a_plugin_that_does_not_import_or_check_is_refused_before_any_work(
        kind: str, plug, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    top, check, says = REFUSALS[kind]
    algo = plug("return good", top=top, check=check)
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", algo, *FAST, "--json"]) == 2
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and algo in errors[0] and says in errors[0], errors
    assert _bench(_suite(tmp_path, ["expert", algo]), "--workers", "1") == 2
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and f"cell 2 of 2 (CartPole-v1 {algo})" in errors[0] and says in errors[0], errors
    assert Store().rows() == []  # refused before the first cell


def test_retry_failed_reruns_only_the_failed_jobs_and_a_plain_resume_reruns_them_too(
        plug, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    algo = plug(FAILURES["raises"][0])
    suite = _suite(tmp_path, [algo, "expert"])
    assert _bench(suite, "--workers", "1") == 1
    line = _errors(capsys.readouterr().err)[1][len("error: "):]
    assert _bench(suite, "--report-only") == 0 and line in (tmp_path / "out" / "report.md").read_text()
    suite.write_text(suite.read_text().replace('"expert"]', '"expert", "random"]'))  # a new cell, never run
    (tmp_path / "marker").touch()
    assert _bench(suite, "--retry-failed", "--workers", "1") == 0
    assert sorted({r["algo"] for r in Store().rows("plugs")}) == sorted([algo, "expert"])  # not "random"
    assert _bench(suite, "--retry-failed", "--workers", "1") == 0  # nothing failed: nothing to re-run
    assert "no failed jobs of suite plugs" in capsys.readouterr().err
    (tmp_path / "marker").unlink()  # broken again: a plain run re-runs a failed job with the missing rows
    suite.write_text(suite.read_text().replace("seeds = 2", "seeds = 3"))
    assert _bench(suite, "--workers", "1") == 1
    errors = _errors(capsys.readouterr().err)
    assert f"{algo} demos=2 seed 2: train failed" in errors[-1], errors
    assert sorted({(r["algo"], r["seed"]) for r in Store().rows("plugs") if r["algo"] == "random"}) == [
        ("random", 0), ("random", 1), ("random", 2)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_plugin_that_never_returns_is_stopped_by_the_cell_timeout(plug, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    hang = "while True:\n        try:\n            time.sleep(1)\n        except BaseException:\n            pass"
    algo = plug(hang)
    before = _children()
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", algo, *FAST, "--json", "--cell-timeout", "5"]) == 1
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and f"{algo} demos=2 seed 0: timed out after 5 s" in errors[0], errors
    suite = _suite(tmp_path, ["expert", algo], extra="cell_timeout = 3600")  # one worker runs both, in order
    assert _bench(suite, "--workers", "1", "--cell-timeout", "5") == 1  # the flag overrides the suite's limit
    errors = _errors(capsys.readouterr().err)
    assert f"{algo} demos=2 seeds 0-1: timed out after 5 s" in errors[1], errors
    assert sorted(r["algo"] for r in Store().rows("plugs")) == ["expert", "expert"]
    assert _children().keys() <= before.keys()  # the killed worker was reaped


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_killed_worker_is_retried_and_one_that_always_dies_fails_without_leaving_a_child(
        plug, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    once = plug("MARKER.touch()\n    os.kill(os.getpid(), signal.SIGKILL)")  # killed on its first try only
    always = plug("os.kill(os.getpid(), signal.SIGKILL)", marker="never")
    before = _children()
    suite = _suite(tmp_path, [once, always, "expert"])
    assert _bench(suite, "--workers", "2") == 1
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 2 and "1 of 3 jobs failed" in errors[0], errors
    assert f"{always} demos=2 seeds 0-1: its worker process died (killed by SIGKILL) on each of 3 tries" in errors[1]
    with sqlite3.connect(tmp_path / "data" / "results.sqlite") as db:
        stored = db.execute("SELECT algo, seed FROM results ORDER BY algo, seed").fetchall()
    assert stored == sorted([("expert", 0), ("expert", 1), (once, 0), (once, 1)])  # every row, once
    assert _children().keys() <= before.keys()  # no worker (nor zombie) outlives the suite


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_killed_driver_leaves_no_process_and_its_resume_stores_every_row_once(plug, tmp_path: Path) -> None:
    """SIGKILL of ``bench`` while one job is stored and another is still training: its workers exit,
    and the resumed suite stores every row exactly once (the slow plug-in is fast once its marker exists)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    slow = plug("MARKER.touch()\n    time.sleep(600)")
    suite = _suite(tmp_path, ["expert", slow])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    argv = [sys.executable, "-m", "alice_il.cli", "bench", str(suite), "--out", str(tmp_path / "out"), "--quiet",
            "--workers", "2"]
    driver = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    db = tmp_path / "data" / "results.sqlite"

    def stored() -> list[tuple[str, int]]:
        if not db.exists():
            return []
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            try:
                return c.execute("SELECT algo, seed FROM results ORDER BY algo, seed").fetchall()
            except sqlite3.OperationalError:
                return []

    deadline = time.time() + 240
    while not (stored() and (tmp_path / "marker").exists()) and time.time() < deadline:
        time.sleep(0.5)
    assert stored() == [("expert", 0), ("expert", 1)] and (tmp_path / "marker").exists(), "the suite did not start"
    workers = _children_of(driver.pid)
    assert workers, "bench started no workers"
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()
    deadline = time.time() + 30  # a worker's watchdog checks its parent every second
    while _alive(workers) and time.time() < deadline:
        time.sleep(0.5)
    assert _alive(workers) == [], "workers outlived the killed bench"
    resumed = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert stored() == sorted([("expert", 0), ("expert", 1), (slow, 0), (slow, 1)])  # every row, once


def _children_of(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pids: list[int]) -> list[int]:
    out = []
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.append(p)
    return out


def test_a_keyboard_interrupt_raised_by_a_plugin_is_its_failure_not_an_interrupt(plug, tmp_path: Path,
                                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    algo = plug("raise KeyboardInterrupt")
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", algo, *FAST, "--json"]) == 1
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and "train failed: raised KeyboardInterrupt without an interrupt (Ctrl-C)" in errors[0]
    suite = _suite(tmp_path, [algo, "expert"])
    assert _bench(suite, "--workers", "1") == 1  # the suite goes on with its other cell
    assert sorted(r["algo"] for r in Store().rows("plugs")) == ["expert", "expert"]


def test_a_thread_a_plugin_leaves_running_does_not_keep_the_command_alive(plug, tmp_path: Path) -> None:
    """The console script exits (with a one-line warning) although a plug-in started non-daemon threads:
    one when it was imported in the command's process (to check it), one in its train."""
    import os
    import shutil
    import subprocess
    import sys

    algo = plug("import threading\n    threading.Thread(target=time.sleep, args=(3600,), name='in-train').start()\n"
                "    return good",  # train runs in a worker process, which is stopped after its job
                top="import threading\nthreading.Thread(target=time.sleep, args=(3600,), name='forever').start()")
    script = shutil.which("alice-il", path=os.path.dirname(sys.executable))
    assert script, "the alice-il console script is installed beside the interpreter"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([script, "run", "--env", "CartPole-v1", "--algo", algo, *FAST, "--json"], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert '"return_mean"' in done.stdout.strip().splitlines()[-1]
    warnings = [ln for ln in done.stderr.splitlines() if ln.startswith("warning: ")]
    assert warnings == ["warning: 1 thread(s) still running after the command finished (forever); exiting without "
                        "waiting for them"], done.stderr[-2000:]


def test_a_plugin_calling_os_exit_fails_its_cell_instead_of_ending_the_command(plug, tmp_path: Path,
                                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Code from outside the package runs in a worker process even with one worker and no time limit."""
    algo = plug("os._exit(0)")
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", algo, *FAST, "--json"]) == 1
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and f"{algo} demos=2 seed 0: its worker process died" in errors[0], errors
    suite = _suite(tmp_path, [algo, "expert"])
    assert _bench(suite, "--workers", "1") == 1
    assert sorted(r["algo"] for r in Store().rows("plugs")) == ["expert", "expert"]


def test_start_by_starts_no_job_after_its_minutes_and_the_running_ones_are_stored(
        plug, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Two workers take the two plug-in jobs at once; both outlast the 9-second ``--start-by``, so
    the third job (expert) never starts; the two started jobs finish and their rows are stored; the
    command exits 3 and the report lists the missing cell; a plain run then computes only it."""
    import time

    until = time.monotonic() + 0.15 * 60 + 0.5  # just after bench's deadline (measured from its call)
    monkeypatch.setenv("START_BY_UNTIL", str(until))
    sleep = "time.sleep(max(0.0, float(os.environ['START_BY_UNTIL']) - time.monotonic()))\n    return good"
    first, second = plug(sleep, marker="never"), plug(sleep, marker="never")
    suite = _suite(tmp_path, [first, second, "expert"])
    assert _bench(suite, "--workers", "2", "--start-by", "0.15") == 3
    err = capsys.readouterr().err
    assert "stopped: suite plugs: 1 of 3 jobs not started (--start-by 0.15 minutes passed)" in err, err
    assert time.monotonic() >= until  # the started jobs were waited for, not stopped
    store = Store()
    assert sorted((r["algo"], r["seed"]) for r in store.rows("plugs")) == sorted(
        [(first, 0), (first, 1), (second, 0), (second, 1)])
    report = (tmp_path / "out" / "report.md").read_text()
    assert "**Partial report** (no job started after --start-by 0.15 minutes)" in report
    assert "- CartPole-v1 expert demos=2: 0/2 seeds" in report
    assert _bench(suite, "--workers", "2") == 0  # the rest: the plug-ins' rows are stored, only expert runs
    assert sorted(r["algo"] for r in store.rows("plugs")).count("expert") == 2
    store.close()


def test_start_by_in_this_process_and_its_refusals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """One worker runs the jobs in this process: a deadline passed before the first job starts none.
    A bad value, or Ray, is refused in one line before any work."""
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    suite = _suite(tmp_path, ["expert", "random"])
    assert _bench(suite, "--workers", "1", "--start-by", "0.0001") == 3
    assert "2 of 2 jobs not started" in capsys.readouterr().err and Store().rows() == []
    for value, says in (("0", "--start-by must be a finite number > 0, got 0"),
                        ("nan", "--start-by must be a finite number > 0, got nan")):
        assert _bench(suite, "--start-by", value) == 2
        errors = _errors(capsys.readouterr().err)
        assert len(errors) == 1 and says in errors[0], errors
    assert _bench(suite, "--start-by", "5", "--backend", "ray") == 2
    errors = _errors(capsys.readouterr().err)
    assert len(errors) == 1 and "--start-by applies to the local backend" in errors[0], errors
    assert Store().rows() == []
