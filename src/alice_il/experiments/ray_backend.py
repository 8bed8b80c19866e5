"""Suites on Ray: each job (a cell's missing seeds) is one Ray task; rows come back to the driver.

``alice-il bench SUITE --backend ray [--address auto|HOST:PORT]``. With an address (or
``$RAY_ADDRESS``) the driver joins that cluster; without one it starts a local Ray bound to
loopback (``127.0.0.1``, no dashboard) with ``--workers`` CPUs and shuts it down afterwards.
A task needs no shared filesystem: it rebuilds its demonstrations and loads the shipped
experts on the worker (deterministically, so the rows equal the local backend's on the same
machine type) and returns its rows through the object store; only the driver writes SQLite.
A task that dies with its worker is retried by Ray (``max_retries``); since the driver stores a
job's rows once, when its result arrives, a retry cannot duplicate rows.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from alice_il.experiments.backends import Job, OnDone, compute
from alice_il.experiments.config import ConfigError

#: Ray retries a task whose worker died this many times before the suite fails.
MAX_RETRIES = 2
THREAD_VARS = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "ALICE_IL_THREADS": "1"}


def _task(job: Job) -> list[dict[str, Any]]:
    import torch

    torch.set_num_threads(1)
    return compute(job)


def connect(address: str | None, workers: int) -> bool:
    """Join the cluster at ``address`` / ``$RAY_ADDRESS``, or start a local loopback Ray; True if
    this call started Ray (and should shut it down)."""
    try:
        import ray
    except ImportError as e:
        raise ConfigError("--backend ray needs Ray: pip install 'alice-il[ray]' (or pip install ray)") from e
    if ray.is_initialized():
        return False
    addr = address or os.environ.get("RAY_ADDRESS")
    if addr:
        ray.init(address=addr, runtime_env={"env_vars": THREAD_VARS}, log_to_driver=False)
        return True
    env = dict(THREAD_VARS)
    # a local cluster shares this machine's files and CPU (OPENBLAS_CORETYPE: alice_il/blas.py)
    for var in ("ALICE_IL_DATA", "ALICE_IL_TRUST_PICKLE", "PYTHONPATH", "OPENBLAS_CORETYPE"):
        if os.environ.get(var):
            env[var] = os.environ[var]
    ray.init(num_cpus=max(1, workers), include_dashboard=False, _node_ip_address="127.0.0.1",
             runtime_env={"env_vars": env}, log_to_driver=False, configure_logging=False)
    return True


def run_ray(jobs: Sequence[Job], on_done: OnDone, *, address: str | None = None, workers: int = 1) -> None:
    import ray

    if not jobs:
        return
    started = connect(address, workers)
    try:
        task = ray.remote(_task).options(num_cpus=1, max_retries=MAX_RETRIES)
        index = {task.remote(job): i for i, job in enumerate(jobs)}
        pending = list(index)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    on_done(index[ref], ray.get(ref))  # raises the task's exception here
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
