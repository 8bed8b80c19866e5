"""The iterative schedule: the paper's Algorithm 1 for any ALICE loss (a stationary policy).

    iterate 0 ← the loss's start (BC on the demonstrations)
    for i = 0, 1, …, N:
        roll out iterate i of every run in the simulator (no expert: labels are never looked at)
        the loss scores iterate i and, before the last, aggregates what its refit trains on
        the loss retires the runs it has decided (they are not rolled out, scored or refitted again)
        if i == N: stop
        iterate i+1 ← the loss's refit (a retired run keeps its last iterate)
    the loss selects an iterate per seed and returns the rows

A *run* is one member of the batched fits: a seed or, with ALICE-Cov's α grid, a seed and one
candidate α. Runs are independent (a seed's fits do not depend on the other members of a batch),
so retiring one changes no other. The schedule rolls out, counts and logs; the loss
(``IterativeLoss``) supplies the rest, so a new loss gets the schedule by implementing its six methods. The roll-out, score,
refit loop itself is ``alice_il.algorithms.iterates.run_iterates`` (DAgger's too).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from tqdm.auto import tqdm

from alice_il import seeds as streams
from alice_il.algorithms.api import TrainInputs, TrainResult
from alice_il.algorithms.iterates import run_iterates
from alice_il.data import rollout
from alice_il.policies import LearnerPolicy
from alice_il.types import Trajectory


@dataclass
class Run:
    """One run of the schedule: its seed, and the mean return and env steps of each iterate's roll-outs."""

    seed: int
    index: int
    returns: list[float] = field(default_factory=list)
    env_steps: int = 0
    retired: bool = False  # decided by the loss: no further roll-outs, scores or refits


class IterativeLoss(Protocol):
    """What the iterative schedule calls (``rollout_stream``, ``record_states``, ``episodes`` and
    ``iterations`` say how it rolls out and how often it refits)."""

    rollout_stream: str
    record_states: bool
    episodes: int
    iterations: int

    def start(self) -> tuple[list[int], list[LearnerPolicy]]:
        """The runs' seeds and their iterate 0 (one policy per run)."""
        ...

    def visit(self, i: int, run: Run, policy: LearnerPolicy, trajs: list[Trajectory]) -> dict[str, Any]:
        """Score iterate ``i`` of ``run`` from its roll-outs ``trajs`` and, for ``i`` < ``iterations``,
        aggregate them; returns the run's history fields of the iterate."""
        ...

    def retire(self, i: int) -> list[int]:
        """After iterate ``i``'s visits: the runs now decided (none: every run continues). A retired
        run is not rolled out or scored again, and ``refit`` returns its last iterate unchanged."""
        ...

    def refit(self, i: int, policies: list[LearnerPolicy], history: list[dict[str, Any]]) -> list[LearnerPolicy]:
        """Iterate ``i`` + 1 of every run (``history``: the rows so far, the last one per visited run is iterate i's)."""
        ...

    def result(self, runs: list[Run], iterates: list[list[LearnerPolicy]], history: list[dict[str, Any]]) -> TrainResult:
        """Each seed's selected iterate and row fields (``iterates[i][r]``: iterate i of run r)."""
        ...


def iterative(task: TrainInputs, loss: IterativeLoss, label: str) -> TrainResult:
    """Train every seed of ``task`` with ``loss`` on the iterative schedule (module docstring)."""
    seeds, start = loss.start()
    runs = [Run(s, r) for r, s in enumerate(seeds)]
    history: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    bar = tqdm(total=loss.iterations + 1, desc=label, disable=None if task.progress else True, leave=False)

    def visit(i: int, policies: list[LearnerPolicy]) -> None:
        for run, policy in zip(runs, policies):
            if run.retired:
                continue
            trajs = rollout(task.env_id, policy, loss.episodes, seed=streams.reset_seed(run.seed, loss.rollout_stream, i),
                            env_kwargs=task.env_kwargs, record_states=loss.record_states)
            run.returns.append(float(np.mean([tr.ret for tr in trajs])))
            run.env_steps += sum(len(tr) for tr in trajs)
            row = {"iteration": i, "seed": run.seed, "charts/rollout_return": run.returns[-1]}
            history.append(row | loss.visit(i, run, policy, trajs) | {"time_s": time.perf_counter() - t0})
        for r in loss.retire(i):
            runs[r].retired = True
        bar.update(1)

    iterates = run_iterates(start, loss.iterations, visit, lambda i, policies: loss.refit(i, policies, history))
    bar.close()
    return loss.result(runs, iterates, history)
