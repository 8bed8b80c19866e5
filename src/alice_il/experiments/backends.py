"""Where a suite's jobs run: in this process, in local worker processes, or on a Ray cluster.

A *job* is one cell and the seeds of it still to compute (``Job``). ``compute(job)`` is pure: it
builds its own demonstrations and experts from the job's config (deterministically: the same
job gives the same rows on any machine of one type) and returns the rows without touching the
results store. The driver (``bench.run_suite``) alone writes rows, so no backend needs a shared
filesystem. Every backend calls ``on_done(index, rows)`` as each job finishes, in completion
order; an exception in a job is raised in the driver after the other running jobs are
cancelled.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from alice_il.experiments.config import ConfigError, RunConfig

BACKENDS = ("local", "ray")
OnDone = Callable[[int, list[dict[str, Any]]], None]


@dataclass(frozen=True)
class Job:
    cell: RunConfig
    seeds: tuple[int, ...]
    refs: tuple[float, float] | None = None
    """Cached (expert, random) reference returns, or None to compute them."""
    log_root: str | None = None


def compute(job: Job) -> list[dict[str, Any]]:
    """One job's rows (no store access; the caller stores them)."""
    from alice_il.experiments.runner import run_cell

    return run_cell(job.cell, list(job.seeds), store=None, progress=False, skip_done=False, refs=job.refs,
                    log_root=Path(job.log_root) if job.log_root else None)


def check_backend(backend: str, address: str | None) -> None:
    """A one-line ConfigError for an unknown backend, or an address without the ray backend."""
    if backend not in BACKENDS:
        raise ConfigError(f"--backend must be one of {BACKENDS}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ConfigError(f"--address {address!r} is a Ray cluster's address: add --backend ray, or drop --address "
                          f"to run on this machine's {backend} workers")


def run_jobs(jobs: Sequence[Job], on_done: OnDone, *, backend: str = "local", workers: int = 1,
             address: str | None = None) -> None:
    check_backend(backend, address)
    if not jobs:
        return
    if backend == "ray":
        from alice_il.experiments.ray_backend import run_ray

        run_ray(jobs, on_done, address=address, workers=workers)
    else:
        run_local(jobs, on_done, workers)


def run_local(jobs: Sequence[Job], on_done: OnDone, workers: int) -> None:
    """In this process (``workers`` = 1) or in spawned worker processes, one thread each."""
    if workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            on_done(i, compute(job))
        return
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=get_context("spawn"), initializer=_worker_init,
                             initargs=(os.getpid(),)) as pool:
        futures: dict[Future[list[dict[str, Any]]], int] = {pool.submit(compute, job): i for i, job in enumerate(jobs)}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    on_done(futures[f], f.result())  # raises the job's exception here
        except BaseException:
            for f in pending:
                f.cancel()
            raise


def _worker_init(parent: int) -> None:
    """One torch thread, and exit when the parent process is gone (it cannot collect rows any
    more; without this, workers of a killed ``bench`` keep computing and then block on its pipe)."""
    import torch

    torch.set_num_threads(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _watch_parent(parent: int, every: float = 1.0) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(every)
