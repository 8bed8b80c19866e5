"""One logging path for every algorithm: a training history written as CSV and TensorBoard.

An algorithm returns its metric rows (``TrainResult.history``: dicts with ``"seed"`` and a
step-like key); the runner writes them once, under the run's log folder:

* ``metrics.csv`` — every row, one column per key (the union over rows);
* TensorBoard event files — every numeric metric as a scalar ``seed<S>/<key>`` against the
  row's step (the first of ``step``, ``round``, ``iteration``, ``t`` it has, else its index);
* Weights & Biases, optionally: with ``ALICE_IL_WANDB=<project>`` set and ``wandb`` installed,
  the same scalars go to a W&B run named after the log folder.

* ``history/seed<S>.json`` — each seed's part of the history (``member_history``: the step key
  and the numeric metrics, thinned to ``ROW_HISTORY_POINTS``), which a plug-in's row carries as
  ``train_history`` (``plugin_rows``) so that a report plots it from the row alone.

``read_scalars(log_dir)`` reads the TensorBoard scalars back (used by the tests).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

from alice_il.utils import atomic_path, atomic_write_text, make_dir, stable_hash

STEP_KEYS = ("step", "round", "iteration", "t")
NOT_METRICS = {"seed", "member", *STEP_KEYS}
#: The most history points per seed a row carries (evenly thinned, the first and last kept).
ROW_HISTORY_POINTS = 200


def _step(row: dict[str, Any], i: int) -> int:
    for k in STEP_KEYS:
        if k in row and isinstance(row[k], int | float):
            return int(row[k])
    return i


def _scalars(row: dict[str, Any]) -> dict[str, float]:
    out = {}
    for k, v in row.items():
        if k in NOT_METRICS or isinstance(v, bool) or not isinstance(v, int | float):
            continue
        if math.isfinite(float(v)):
            out[k] = float(v)
    return out


def member_history(rows: list[dict[str, Any]], seed: int, limit: int = ROW_HISTORY_POINTS) -> list[dict[str, Any]]:
    """The history rows of ``seed`` (those without a seed belong to every seed) as a row carries
    them: the step-like key and the numeric metrics (non-finite as None), at most ``limit`` rows."""
    mine = [r for r in rows if r.get("seed", seed) == seed]
    out = []
    for i, r in enumerate(mine):
        point: dict[str, Any] = {k: r[k] for k in STEP_KEYS if isinstance(r.get(k), int | float)} or {"step": i}
        for k, v in r.items():
            if k not in NOT_METRICS and isinstance(v, int | float) and not isinstance(v, bool):
                point[str(k)] = float(v) if math.isfinite(float(v)) else None
        out.append(point)
    if len(out) > limit:
        keep = sorted({round(j * (len(out) - 1) / (limit - 1)) for j in range(limit)})
        out = [out[j] for j in keep]
    return out


def cell_dir(log_root: str | Path, cfg: Any) -> Path:
    """The folder under ``log_root`` that a cell's history goes into (``runner._run_seeds`` names it
    so: env, algorithm and a hash of the cell's config)."""
    return Path(log_root) / (f"{cfg.env.replace('/', '_').replace(':', '_')}-{cfg.algo.replace(':', '_')}-"
                             f"{stable_hash(cfg.cell())}")


def seed_file(log_dir: str | Path, seed: int) -> Path:
    """Where ``write_history`` puts seed ``seed``'s part of the history."""
    return Path(log_dir) / "history" / f"seed{int(seed)}.json"


def read_member_history(log_dir: str | Path, seed: int) -> list[dict[str, Any]] | None:
    """Seed ``seed``'s history as ``write_history`` wrote it under ``log_dir``; None if there is none."""
    p = seed_file(log_dir, seed)
    if not p.is_file():
        return None
    got = json.loads(p.read_text())
    return got if isinstance(got, list) else None


def write_history(log_dir: str | Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` as ``log_dir/metrics.csv``, each seed's part as ``history/seed<S>.json`` and
    TensorBoard scalars (see the module docstring)."""
    if not rows:
        return
    log_dir = make_dir(log_dir)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_path(log_dir / "metrics.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    for seed in sorted({r["seed"] for r in rows if isinstance(r.get("seed"), int) and not isinstance(r["seed"], bool)}):
        make_dir(seed_file(log_dir, seed).parent)
        atomic_write_text(seed_file(log_dir, seed), json.dumps(member_history(rows, seed), allow_nan=False))
    per_seed: dict[Any, int] = defaultdict(int)
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is a dependency; tolerate a broken install
        return
    writer = SummaryWriter(str(log_dir))
    wb = _wandb(log_dir)
    try:
        for row in rows:
            seed = row.get("seed", "all")
            step = _step(row, per_seed[seed])
            per_seed[seed] += 1
            for k, v in _scalars(row).items():
                writer.add_scalar(f"seed{seed}/{k}", v, step)
            if wb is not None:
                wb.log({f"seed{seed}/{k}": v for k, v in _scalars(row).items()})
    finally:
        writer.close()
        if wb is not None:
            wb.finish()


def _wandb(log_dir: Path) -> Any:
    project = os.environ.get("ALICE_IL_WANDB")
    if not project:
        return None
    try:
        import wandb
    except ImportError:
        return None
    return wandb.init(project=project, name=log_dir.name, dir=str(log_dir), reinit=True)


def read_scalars(log_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """The TensorBoard scalars under ``log_dir``: tag -> [(step, value)]."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags().get("scalars", [])}
