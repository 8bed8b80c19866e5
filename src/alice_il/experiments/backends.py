"""Where a suite's jobs run: in this process, in local worker processes, or on a Ray cluster.

A *job* is one cell and the seeds of it still to compute (``Job``). ``compute(job)`` is pure: it
builds its own demonstrations and experts from the job's config (deterministically: the same
job gives the same rows on any machine of one type) and returns the rows without touching the
results store. The driver (``bench.run_suite``) alone writes rows, so no backend needs a shared
filesystem. Every backend calls ``on_done(index, rows)`` as each job finishes, in completion
order, and ``on_failed(index, error)`` (a ``runner.CellFailed``: one line naming the cell and the
cause) for a job that failed; the other jobs go on. ``compute`` never raises for a failed job: it
returns one failure record in place of the rows (``failure_of`` reads it), so a failure travels
back from any backend the way rows do.

The local backend runs each job in one of ``workers`` spawned processes, one job at a time per
process, so it knows which job a process was running when it died: a job whose process dies
(killed, out of memory, ``os._exit``) is retried on a new process up to ``MAX_RETRIES`` times,
then fails; a job running longer than ``timeout`` seconds has its process killed and fails
("timed out"). Every process is reaped when the run ends, however it ends. With ``workers`` = 1
and no ``timeout`` the jobs run in this process instead (nothing to spawn, nothing to kill).
A ``start_by`` deadline (a ``time.monotonic()`` value) stops the local backend from starting jobs
after it: the jobs running then finish and report as usual, and ``run_jobs`` returns how many were
never started, so a run of limited length loses no started work.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from typing import Any

from alice_il.experiments.config import CellFailed, ConfigError, RunConfig
from alice_il.utils import describe_exception, format_exception, set_torch_threads

BACKENDS = ("local", "ray")
OnDone = Callable[[int, list[dict[str, Any]]], None]
OnFailed = Callable[[int, CellFailed], None]
#: A job whose local worker process dies is retried this many times before it fails.
MAX_RETRIES = 2
_FAILED = "__alice_il_job_failed__"


@dataclass(frozen=True)
class Job:
    cell: RunConfig
    seeds: tuple[int, ...]
    refs: tuple[float, float] | None = None
    """Cached (expert, random) reference returns, or None to compute them."""
    log_root: str | None = None


def job_label(job: Job) -> str:
    from alice_il.experiments.runner import cell_label

    return cell_label(job.cell, job.seeds)


def compute(job: Job) -> list[dict[str, Any]]:
    """One job's rows (no store access; the caller stores them), or one failure record in their
    place if the job failed (``failure_of``). Only an interrupt propagates."""
    from alice_il.experiments.plugin_rows import described, log_root
    from alice_il.experiments.runner import run_cell

    try:
        with log_root(job.cell, job.seeds, job.log_root) as root:  # a plug-in's rows: plugin_rows
            rows = run_cell(job.cell, list(job.seeds), store=None, progress=False, skip_done=False, refs=job.refs,
                            log_root=root)
            return described(job.cell, rows, root)
    except KeyboardInterrupt:
        raise
    except CellFailed as e:
        return [{_FAILED: e.line, "detail": e.detail}]
    except BaseException as e:  # a refusal met only here (e.g. a plug-in that does not import on this worker)
        return [{_FAILED: f"{job_label(job)}: {describe_exception(e)}", "detail": format_exception(e)}]


def failure_of(rows: list[dict[str, Any]]) -> CellFailed | None:
    """The failure ``compute`` returned in place of rows, or None for rows."""
    if len(rows) == 1 and _FAILED in rows[0]:
        return CellFailed(str(rows[0][_FAILED]), str(rows[0].get("detail", "")))
    return None


def _raise(i: int, error: CellFailed) -> None:
    raise error


def _split(on_done: OnDone, on_failed: OnFailed) -> OnDone:
    def done(i: int, rows: list[dict[str, Any]]) -> None:
        failure = failure_of(rows)
        if failure is None:
            on_done(i, rows)
        else:
            on_failed(i, failure)

    return done


def check_backend(backend: str, address: str | None) -> None:
    """A one-line ConfigError for an unknown backend, or an address without the ray backend."""
    if backend not in BACKENDS:
        raise ConfigError(f"--backend must be one of {BACKENDS}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ConfigError(f"--address {address!r} is a Ray cluster's address: add --backend ray, or drop --address "
                          f"to run on this machine's {backend} workers")


def check_start_by(backend: str, start_by: float | None) -> None:
    """``--start-by`` is for the local backend: a Ray cluster is given every job at once."""
    if backend == "ray" and start_by is not None:
        raise ConfigError("--start-by applies to the local backend (a Ray cluster is given every job at once); "
                          "on Ray drop it")


def run_jobs(jobs: Sequence[Job], on_done: OnDone, *, backend: str = "local", workers: int = 1,
             address: str | None = None, on_failed: OnFailed | None = None, timeout: float | None = None,
             start_by: float | None = None) -> int:
    """Run ``jobs`` on ``backend``; ``on_failed`` defaults to raising the failure in the driver
    (the other jobs are then stopped). ``timeout`` (seconds per job) and ``start_by`` (no job starts
    after this ``time.monotonic()`` value) are for the local backend. Returns the number of jobs
    not started."""
    check_backend(backend, address)
    if backend == "ray" and timeout:
        raise ConfigError("--cell-timeout (cell_timeout) applies to the local backend; on Ray drop it "
                          "(--cell-timeout 0 overrides a suite's)")
    check_start_by(backend, start_by)
    if not jobs:
        return 0
    if backend == "ray":
        from alice_il.experiments.ray_backend import run_ray

        run_ray(jobs, _split(on_done, on_failed or _raise), address=address, workers=workers)
        return 0
    return run_local(jobs, on_done, workers, timeout=timeout, on_failed=on_failed, start_by=start_by)


def run_local(jobs: Sequence[Job], on_done: OnDone, workers: int, *, timeout: float | None = None,
              on_failed: OnFailed | None = None, start_by: float | None = None) -> int:
    """In this process (``workers`` = 1, no ``timeout``) or in spawned worker processes (see the
    module docstring); the number of jobs not started because ``start_by`` had passed."""
    fail = on_failed or _raise
    done = _split(on_done, fail)
    if workers <= 1 and not timeout and not any(runs_user_code(j.cell) for j in jobs):
        set_torch_threads()  # the work, in this process, with a worker's threads
        for i, job in enumerate(jobs):
            if start_by is not None and time.monotonic() >= start_by:
                return len(jobs) - i
            done(i, compute(job))
        return 0
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    pool = _Pool(jobs, done, fail, max(1, workers), timeout or None, start_by)
    pool.run()
    return len(pool.todo)


def runs_user_code(cell: RunConfig) -> bool:
    """Whether a cell runs code from outside the package (a ``module:attr`` algorithm or expert, a
    ``module:Env-vN`` env): such a cell is always computed in a worker process, so that code calling
    ``os._exit`` or crashing the interpreter fails its cell instead of ending the command."""
    return any(isinstance(spec, str) and ":" in spec and not spec.startswith("alice_il.")
               for spec in (cell.algo, cell.env, cell.expert))


class _Worker:
    """A spawned worker process, its pipe, and the job it runs (index; when it started computing)."""

    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, os.getpid()), name="alice-il-worker")
        self.proc.start()
        child.close()
        self.job: int | None = None
        self.since: float | None = None

    def give(self, i: int, job: Job) -> None:
        self.conn.send(job)
        self.job, self.since = i, None

    def poll(self) -> Any:
        """The running job's result, ``_RUNNING``, or None if the process died without one."""
        alive = self.proc.is_alive()
        try:
            while self.conn.poll():
                tag, value = self.conn.recv()
                if tag == "done":
                    return value
                self.since = time.monotonic()  # "started": its imports are done, the job's clock runs
        except (EOFError, OSError):
            return None
        return _RUNNING if alive else None

    def stop(self) -> int | None:
        """End the process (asked if idle, killed if busy) and reap it; its exit code."""
        if self.job is None and self.proc.is_alive():
            try:
                self.conn.send(None)
                self.proc.join(5)
            except OSError:
                pass
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        code = self.proc.exitcode
        self.conn.close()
        self.proc.close()
        return code


_RUNNING = object()


class _Pool:
    """Up to ``workers`` worker processes, each running one job at a time (see the module docstring)."""

    def __init__(self, jobs: Sequence[Job], on_done: OnDone, on_failed: OnFailed, workers: int,
                 timeout: float | None, start_by: float | None = None) -> None:
        self.jobs, self.on_done, self.on_failed, self.timeout = jobs, on_done, on_failed, timeout
        self.start_by = start_by
        self.workers = min(workers, len(jobs))
        self.todo = deque(range(len(jobs)))
        self.tries = [0] * len(jobs)
        self.pool: list[_Worker] = []
        self.ctx = get_context("spawn")

    def run(self) -> None:
        try:
            while (self.todo and not self._closed()) or self._busy():
                self._assign()
                busy = self._busy()
                wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=self._until_deadline(busy))
                for w in busy:
                    self._check(w)
        finally:
            for w in self.pool:
                w.stop()
            self.pool.clear()

    def _busy(self) -> list[_Worker]:
        return [w for w in self.pool if w.job is not None]

    def _closed(self) -> bool:
        """Whether the ``start_by`` deadline has passed: no job starts any more."""
        return self.start_by is not None and time.monotonic() >= self.start_by

    def _assign(self) -> None:
        while self.todo and not self._closed():
            w = next((w for w in self.pool if w.job is None), None)
            if w is None:
                if len(self.pool) >= self.workers:
                    return
                w = _Worker(self.ctx)
                self.pool.append(w)
            i = self.todo.popleft()
            try:
                w.give(i, self.jobs[i])
            except OSError:  # it died while idle: replace it; the job waits for the next one
                self.todo.appendleft(i)
                self._drop(w)

    def _until_deadline(self, busy: list[_Worker]) -> float | None:
        started = [w.since for w in busy if w.since is not None]
        if self.timeout is None or not started:
            return None  # a "started" message or a result wakes the wait
        return max(0.0, min(started) + self.timeout - time.monotonic())

    def _check(self, w: _Worker) -> None:
        i = w.job
        assert i is not None
        got = w.poll()
        if got is _RUNNING:
            if self.timeout is not None and w.since is not None and time.monotonic() - w.since >= self.timeout:
                self._drop(w)  # killed: a job that does not return would hold its process for good
                self.on_failed(i, CellFailed(f"{job_label(self.jobs[i])}: timed out after {self.timeout:g} s "
                                             "(its worker process was killed)"))
            return
        if got is not None:
            w.job = None
            self.on_done(i, got)
            return
        how = _exit_text(self._drop(w))
        self.tries[i] += 1
        if self.tries[i] <= MAX_RETRIES:
            self.todo.appendleft(i)
        else:
            self.on_failed(i, CellFailed(f"{job_label(self.jobs[i])}: its worker process died ({how}) on each of "
                                         f"{self.tries[i]} tries"))

    def _drop(self, w: _Worker) -> int | None:
        self.pool.remove(w)
        return w.stop()


def _exit_text(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


def _serve(conn: Connection, parent: int) -> None:
    """A worker process: compute each job sent until told to stop (None) or the pipe closes.
    Ctrl-C is the driver's to handle: it stops the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_init(parent)
    try:
        while True:
            job = conn.recv()
            if job is None:
                return
            conn.send(("started", None))
            rows = compute(job)
            try:
                conn.send(("done", rows))
            except (BrokenPipeError, EOFError, ConnectionError):
                raise
            except Exception as e:  # rows that do not pickle: the job failed, the worker goes on
                conn.send(("done", [{_FAILED: f"{job_label(job)}: returning its rows failed: {describe_exception(e)}",
                                     "detail": format_exception(e)}]))
    except (BrokenPipeError, EOFError, ConnectionError):  # the driver is gone: nobody to report to
        return


def _worker_init(parent: int) -> None:
    """One torch thread, a thread lock for progress bars (tqdm's default is a multiprocessing
    semaphore, which a killed worker would leave for the resource tracker to warn about), and exit
    when the parent process is gone (it cannot collect rows any more; without this, workers of a
    killed ``bench`` keep computing and then block on its pipe)."""
    import torch
    from tqdm import tqdm

    from alice_il.experiments import runner  # noqa: F401 (imported before a job's clock starts)

    torch.set_num_threads(1)
    tqdm.set_lock(threading.RLock())
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _watch_parent(parent: int, every: float = 1.0) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(every)
