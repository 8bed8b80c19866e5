"""The cache of fits: CPU of a mini-suite with the cache off and on, and its rows identical.

Runs one preset's cells (``mountaincar/goldilocks`` × bc, alice, alice-cov, alice-cov forward,
alice-fail at ``--steps 2000``, seeds 0–2 batched, ``runner.run_cell``) twice in this process, each
side from its own fresh data folder: with ``ALICE_IL_FIT_CACHE=0`` and with the cache on (cold at
the first cell). The sides alternate cell by cell, so the machine's load weighs on both alike.
Prints each side's CPU seconds (``time.process_time``), the ratio off / on, the members read from
the cache and trained, and the number of row fields that differ (must be 0; timing fields aside).

    python benchmarks/fit_cache.py [--steps 2000] [--seeds 3] [--preset mountaincar/goldilocks] [--json]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from alice_il.algorithms import fit_cache
from alice_il.experiments.config import RunConfig
from alice_il.experiments.presets import apply_preset
from alice_il.experiments.provenance import code_digest
from alice_il.experiments.runner import is_timing, run_cell
from alice_il.parse import from_dict

CELLS: list[tuple[str, str, dict[str, Any]]] = [("bc", "bc", {}), ("alice", "alice", {}), ("alice-cov", "alice-cov", {}),
                                                 ("alice-cov forward", "alice-cov", {"variant": "forward"}),
                                                 ("alice-fail", "alice-fail", {})]


def _side(root: Path, name: str, on: bool) -> dict[str, str]:
    return {"ALICE_IL_DATA": str(root / name), "ALICE_IL_FIT_CACHE": "1" if on else "0"}


def _run(cfg: RunConfig, seeds: list[int], env: dict[str, str]) -> tuple[list[dict[str, Any]], float, dict[str, int]]:
    os.environ.update(env)
    before, t = dict(fit_cache.STATS), time.process_time()
    rows = run_cell(cfg, seeds, progress=False)
    cpu = time.process_time() - t
    return rows, cpu, {k: fit_cache.STATS[k] - before[k] for k in before}


def _differences(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> list[str]:
    return sorted({k for ra, rb in zip(a, b) for k in set(ra) | set(rb) if not is_timing(k) and ra.get(k) != rb.get(k)})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="mountaincar/goldilocks")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(a.seeds))
    for _, algo, _ in CELLS:  # the code digests, hashed once, before either side is timed
        code_digest(algo)
    code_digest()
    cpu = {"off": 0.0, "on": 0.0}
    counts = {"hits": 0, "trained": 0}
    cells: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, algo, params in CELLS:
            cfg = from_dict(RunConfig, apply_preset({"preset": a.preset, "algo": algo, "steps": a.steps, "params": params}))
            off, cpu_off, _ = _run(cfg, seeds, _side(Path(tmp), "off", False))
            on, cpu_on, n = _run(cfg, seeds, _side(Path(tmp), "on", True))
            cpu["off"] += cpu_off
            cpu["on"] += cpu_on
            counts = {k: counts[k] + n[k] for k in counts}
            cells[label] = {"cpu_off_s": round(cpu_off, 1), "cpu_on_s": round(cpu_on, 1), **n,
                            "differing_fields": _differences(off, on)}
            print(f"{label}: {cells[label]}", file=sys.stderr, flush=True)
    res = {"preset": a.preset, "steps": a.steps, "seeds": a.seeds, "cpu_off_s": round(cpu["off"], 1),
           "cpu_on_s": round(cpu["on"], 1), "off_over_on": round(cpu["off"] / cpu["on"], 2), **counts,
           "differing_fields": sum(len(c["differing_fields"]) for c in cells.values()), "cells": cells,
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
    if a.json:
        print(json.dumps(res))
        return
    print(f"{a.preset}, {a.seeds} seeds, {a.steps} steps: CPU {res['cpu_off_s']} s with the cache off, "
          f"{res['cpu_on_s']} s on ({res['off_over_on']}x); {counts['hits']} members read, {counts['trained']} trained; "
          f"{res['differing_fields']} row fields differ")
    for k, v in cells.items():
        print(f"  {k:18s} off {v['cpu_off_s']:7.1f} s  on {v['cpu_on_s']:7.1f} s  hits {v['hits']:3d}  "
              f"trained {v['trained']:3d}  differing {v['differing_fields']}")


if __name__ == "__main__":
    main()
