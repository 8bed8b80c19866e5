"""Ray backend vs the local process pool: wall time of the same N jobs, in the same run.

Runs a small suite (N single-cell jobs: CartPole BC with N learner sizes, 3 seeds each) twice
from fresh data folders — once with ``--backend local --workers W`` and once with ``--backend
ray`` on a local Ray started on loopback with W CPUs — and prints the scaling efficiency
(local wall / Ray wall, Ray's start-up excluded and included) and Ray's overhead per job
(the extra wall time per job, times the workers), with its ratio to the 1 s target. Then it runs
the suite split into one job per seed (``--seeds-per-job 1``, fresh data folders) on both
backends and prints the same figures for those jobs (Ray against the local pool, both split). No
fit is cached (``ALICE_IL_FIT_CACHE=0``), so every run trains what it times. The rows of all three runs are checked to be identical. With ``--extrapolate SUITE`` it also estimates the wall time
of SUITE on a cluster of ``--cpus`` CPUs from that suite's job times (read from the results
store, i.e. a finished ``alice-il bench SUITE``): makespan ≈ max(longest job, Σ jobs / cpus)
plus the measured per-job overhead, a lower bound that assumes perfect packing.

    python benchmarks/ray_scaling.py [--jobs 8] [--workers 2] [--extrapolate regimes --cpus 32] [--json]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import csv
import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

#: Seeds per cell (one job per cell, or one per seed with ``--seeds-per-job 1``).
SEEDS = 3


def _results(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without their timing columns, in one order (jobs of one seed finish in any order)."""
    keep = [{k: v for k, v in r.items() if k != "group_train_s"} for r in rows]
    return sorted(keep, key=lambda r: json.dumps(r, sort_keys=True))


def suite_text(n_jobs: int) -> str:
    sizes = ", ".join(f"[{16 + i}]" for i in range(n_jobs))
    return (f'description = "ray scaling"\nseeds = {SEEDS}\n[defaults]\ndemos = 5\nsteps = 3000\neval_episodes = 5\n'
            f'heldout = 1\n[[grid]]\nenv = "CartPole-v1"\nalgo = "bc"\nhidden = [{sizes}]\n')


#: Ray's overhead per job may be at most this (seconds; issue #46).
OVERHEAD_TARGET_S = 1.0


def timed_suite(suite: Path, root: Path, backend: str, workers: int,
                seeds_per_job: int | None = None) -> tuple[float, list[dict[str, Any]]]:
    from alice_il.experiments.bench import run_suite

    name = backend if seeds_per_job is None else f"{backend}-{seeds_per_job}"
    os.environ["ALICE_IL_DATA"] = str(root / name)
    t = time.perf_counter()
    out = run_suite(str(suite), out=root / f"out-{name}", progress=False, workers=workers, backend=backend,
                    seeds_per_job=seeds_per_job)
    wall = time.perf_counter() - t
    rows = [{k: v for k, v in r.items() if k not in ("wall_s",)} for r in csv.DictReader((out / "results.csv").open())]
    return wall, rows


def job_times(suite: str, store_path: Path | None) -> list[float]:
    """Per job (a cell's seeds trained together): its wall time, from the stored rows of ``suite``."""
    from alice_il.experiments.store import Store

    store = Store(store_path) if store_path else Store()
    jobs: dict[str, float] = defaultdict(float)
    for r in store.rows(suite):
        cell = json.dumps({k: v for k, v in r["config"].items() if k != "seed"}, sort_keys=True)
        jobs[cell] += float(r.get("wall_s") or 0.0)
    store.close()
    return sorted(jobs.values(), reverse=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--extrapolate", default=None, help="a suite whose stored rows give the job times")
    ap.add_argument("--store", default=None, help="results store to read them from (default: the data folder's)")
    ap.add_argument("--cpus", type=int, default=32)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    from alice_il.experiments.ray_backend import local_cluster

    # No cache of fits: the Ray workers keep the data folder they started with, so the split run's
    # workers would read the first Ray run's fits and time cache reads, not training.
    os.environ["ALICE_IL_FIT_CACHE"] = "0"
    data_before = os.environ.get("ALICE_IL_DATA")
    root = Path(tempfile.mkdtemp(prefix="ray-scaling-"))
    suite = root / "scaling.toml"
    suite.write_text(suite_text(a.jobs))
    local_wall, local_rows = timed_suite(suite, root, "local", a.workers)
    local_split_wall, local_split_rows = timed_suite(suite, root, "local", a.workers, seeds_per_job=1)
    os.environ["ALICE_IL_DATA"] = str(root / "ray")  # the cluster's workers inherit it
    t = time.perf_counter()
    with local_cluster(a.workers):  # the bench path's loopback cluster, started here to time its start-up
        startup = time.perf_counter() - t
        ray_wall, ray_rows = timed_suite(suite, root, "ray", a.workers)
        split_wall, split_rows = timed_suite(suite, root, "ray", a.workers, seeds_per_job=1)
    overhead = max(0.0, ray_wall - local_wall) * a.workers / a.jobs
    split_jobs = a.jobs * SEEDS
    split_overhead = max(0.0, split_wall - local_split_wall) * a.workers / split_jobs
    res: dict[str, Any] = {
        "jobs": a.jobs, "workers": a.workers, "local_wall_s": round(local_wall, 2), "ray_wall_s": round(ray_wall, 2),
        "ray_startup_s": round(startup, 2), "efficiency": round(local_wall / ray_wall, 3),
        "efficiency_with_startup": round(local_wall / (ray_wall + startup), 3),
        "overhead_per_job_s": round(overhead, 3), "overhead_target_ratio": round(overhead / OVERHEAD_TARGET_S, 3),
        "split": {"seeds_per_job": 1, "jobs": split_jobs, "local_wall_s": round(local_split_wall, 2),
                  "ray_wall_s": round(split_wall, 2), "efficiency": round(local_split_wall / split_wall, 3), "overhead_per_job_s": round(split_overhead, 3),
                  "overhead_target_ratio": round(split_overhead / OVERHEAD_TARGET_S, 3)},
        "rows_identical": (_results(local_rows) == _results(ray_rows) == _results(split_rows)
                           == _results(local_split_rows)),
    }
    if data_before is not None:
        os.environ["ALICE_IL_DATA"] = data_before
    else:
        os.environ.pop("ALICE_IL_DATA", None)
    if a.extrapolate:
        times = job_times(a.extrapolate, Path(a.store) if a.store else None)
        if times:
            total, longest = sum(times), times[0]
            over = res["overhead_per_job_s"] * len(times) / a.cpus
            res["extrapolation"] = {
                "suite": a.extrapolate, "jobs": len(times), "cpu_hours": round(total / 3600, 2),
                "longest_job_min": round(longest / 60, 1), "cpus": a.cpus,
                "makespan_min": round((max(longest, total / a.cpus) + over) / 60, 1),
                "one_process_hours": round(total / 3600, 2),
            }
        else:
            res["extrapolation"] = {"suite": a.extrapolate, "error": "no stored rows: run alice-il bench first"}
    if not a.json:
        for k, v in res.items():
            print(f"{k:28s} {v}")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
