"""What a plug-in's rows record besides what the runner makes, so a report reads right from the
stored rows alone, without the plug-in's code (``--report-only``, ``alice-il leaderboard``).

A plug-in algorithm (``module:attr``) always runs in a worker process (``backends.compute``),
where its module is imported. There, each of its rows gains:

* ``algo_name`` — the name it registered under (``@algorithm("my-algo", ...)``), which reports
  label it by (its import path, ``algo``, goes into a footnote);
* ``algo_needs`` — what it needs with the cell's params (``Spec.needs_of``);
* ``train_history`` — the seed's training history (``TrainResult.history``, as
  ``logs.member_history`` keeps it), which the report plots by its keys; the runner writes it
  under the job's log folder (a temporary one where the job has none) and it is read back here.

The row's content hash (``row_digest``) is recomputed over the new fields. Built-in rows are
left as the runner makes them, and none of these fields enters a row's key: a row keeps its key
and its results; only the rows of plug-ins that are newly computed carry the fields. A report
falls back without them (the import path as the label, no history plot).
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from alice_il.experiments.config import RunConfig
from alice_il.experiments.logs import cell_dir, read_member_history, seed_file


def is_plugin(cfg: RunConfig) -> bool:
    return ":" in cfg.algo


@contextlib.contextmanager
def log_root(cfg: RunConfig, seeds: Sequence[int], root: str | None) -> Iterator[Path | None]:
    """The log folder to run a job in: ``root``; for a plug-in a temporary one when there is none,
    with any history an earlier run of these seeds left there removed first."""
    if not is_plugin(cfg):
        yield Path(root) if root else None
        return
    with contextlib.ExitStack() as stack:
        path = Path(root) if root else Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="alice-il-logs-")))
        for s in seeds:
            seed_file(cell_dir(path, cfg), s).unlink(missing_ok=True)
        yield path


def described(cfg: RunConfig, rows: list[dict[str, Any]], root: Path | None) -> list[dict[str, Any]]:
    """``rows`` of a plug-in with its registered name, its needs and each seed's training history
    (read from ``root``), their ``row_digest`` recomputed; other rows as they are."""
    if not is_plugin(cfg):
        return rows
    from alice_il.experiments.runner import check_algorithm
    from alice_il.experiments.store import row_digest

    spec, _, needs = check_algorithm(cfg, sim_state=True)
    out = []
    for row in rows:
        extra: dict[str, Any] = {"algo_name": spec.name, "algo_needs": sorted(needs)}
        history = read_member_history(cell_dir(root, cfg), int(row["seed"])) if root is not None else None
        if history:
            extra["train_history"] = history
        new = {**{k: v for k, v in row.items() if k != "row_digest"}, **extra}
        new["row_digest"] = row_digest(new)
        out.append(new)
    return out
