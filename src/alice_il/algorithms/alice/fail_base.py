"""The FAIL losses on the two schedules: what ALICE-FAIL (Loss 2, ``fail.py``) and ALICE-Cov-FAIL
(Loss 3, ``cov_fail.py``) share, each overriding only what differs — their training rows and
objective (and, forward, how a step's rows are built and the roll-ins advanced).

* ``FailIterative`` (``iterative.py``'s loss): scores every iterate by its on-policy MMD² to the
  demonstrations (and its bootstrap spread, for ``selection = "mmd-guarded"``), aggregates what the
  subclass trains on, refits the ensemble on ``train_rows()`` and selects an iterate per seed.
* ``FailStages`` (``forward.py``'s loss, one step per stage): builds step t's rows
  (``step``), fits π_t warm-started from π_{t−1}, and advances the roll-ins by π_t (``advance``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.algorithms.alice.fail_fit import ensemble, fit_fail, refit, sample_actions, snapshot
from alice_il.algorithms.alice.fail_loss import TIME_BUCKETS, Objective, Rows
from alice_il.algorithms.alice.fail_score import onpolicy_mmd2_bootstrap
from alice_il.algorithms.alice.fail_seed import BOOTSTRAP, RollIns, SeedState, close, select, setup
from alice_il.algorithms.alice.iterative import Run
from alice_il.algorithms.api import Trained, TrainInputs, TrainResult
from alice_il.policies import LearnerPolicy
from alice_il.types import Trajectory

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_fail import FailSettings


class FailIterative:
    """A FAIL loss on the iterative schedule (module docstring). Subclasses set ``algo``,
    ``div_key`` (the history key of the refit's divergence) and ``stream`` (the seeds' minibatch
    stream), build ``objective`` and ``joint_e`` (the expert's joint embeddings the on-policy MMD²
    is measured against), and implement ``aggregate``, ``train_rows`` and ``extra``."""

    rollout_stream = "fail-rollout"
    record_states = True
    algo = ""
    div_key = ""
    stream = 0
    objective: Objective
    joint_e: torch.Tensor

    def __init__(self, task: TrainInputs, cfg: FailSettings, start: list[LearnerPolicy]) -> None:
        self.task, self.cfg, self.starts = task, cfg, start
        self.space, self.pcfg = task.space, cfg.bc.policy.resolved(task.space)
        self.episodes, self.iterations = cfg.episodes, cfg.iterations
        self.horizon, self.fmap, self.seeds = setup(task.demos, task.env_id, task.space, cfg, task.seeds, start,
                                                    task.env_kwargs, stream=self.stream)

    def start(self) -> tuple[list[int], list[LearnerPolicy]]:
        self.model = ensemble(self.starts)
        return list(self.task.seeds), list(self.starts)

    def visit(self, i: int, run: Run, policy: LearnerPolicy, trajs: list[Trajectory]) -> dict[str, Any]:
        s = self.seeds[run.index]
        onp, boot = onpolicy_mmd2_bootstrap(self.fmap, s.index, trajs, self.joint_e[s.index], self.horizon, TIME_BUCKETS,
                                            streams.rng(s.seed, "fail-bootstrap", i), BOOTSTRAP)
        s.onp.append(onp)
        s.boot.append(boot)
        row: dict[str, Any] = {"mmd2/onpolicy": onp}
        if i < self.iterations:
            row |= self.aggregate(i, s, trajs)
        return row

    def retire(self, i: int) -> list[int]:
        return []  # every seed's ensemble member is refitted each iterate

    def refit(self, i: int, policies: list[LearnerPolicy], history: list[dict[str, Any]]) -> list[LearnerPolicy]:
        rows, states = self.train_rows()
        loss, div = refit(self.model, rows, states, [s.sim for s in self.seeds], [s.rng for s in self.seeds],
                          self.objective, self.cfg, self.pcfg, self.space)
        for s in self.seeds:
            s.div.append(div[s.index])
            history[s.index - len(self.seeds)].update({"losses/surrogate": float(loss[s.index]),
                                                       self.div_key: float(div[s.index])})
        return snapshot(self.model, self.pcfg, self.space, self.starts)

    def result(self, runs: list[Run], iterates: list[list[LearnerPolicy]], history: list[dict[str, Any]]) -> TrainResult:
        out, infos = select(self.algo, self.cfg, iterates, self.seeds, runs, self.fmap, self.extra())
        close(self.seeds)
        return TrainResult([Trained(p, info, {"init": p0}) for p, info, p0 in zip(out, infos, self.starts)], history)

    def aggregate(self, i: int, s: SeedState, trajs: list[Trajectory]) -> dict[str, Any]:
        """Add iterate ``i``'s roll-outs to what the refit trains on; returns history fields."""
        raise NotImplementedError

    def train_rows(self) -> tuple[Rows, Sequence[np.ndarray]]:
        """The refit's padded rows and, per seed, the simulator states its continuous actions are drawn at."""
        raise NotImplementedError

    def extra(self) -> list[dict[str, Any]]:
        """Per seed: the loss's own row fields."""
        raise NotImplementedError


class FailStages:
    """A FAIL loss on the forward schedule, one step per stage (module docstring). Subclasses set
    ``algo``, ``div_key`` and ``stream`` and implement ``step``, ``advance`` and ``extra``."""

    algo = ""
    div_key = ""
    stream = 0

    def __init__(self, task: TrainInputs, cfg: FailSettings, start: list[LearnerPolicy]) -> None:
        self.task, self.cfg, self.starts = task, cfg, start
        self.space, self.pcfg = task.space, cfg.bc.policy.resolved(task.space)
        self.horizon, self.fmap, self.seeds = setup(task.demos, task.env_id, task.space, cfg, task.seeds, start,
                                                    task.env_kwargs, stream=self.stream)
        self.rngs = [s.rng for s in self.seeds]
        self.history: list[dict[str, Any]] = []

    def start(self) -> tuple[int, int]:
        self.model = ensemble(self.starts)
        self.lanes = [RollIns.reset(s, self.cfg.episodes, self.pcfg.history, self.space) for s in self.seeds]
        return self.horizon, 1

    def stage(self, t: int, t1: int) -> bool:
        """Fit π_t on step t's rows and advance every seed's roll-ins by it."""
        step = self.step(t)
        if step is None:
            return False
        rows, states, objective, fields = step
        if not self.space.discrete:
            rows = sample_actions(self.model, rows, states, [s.sim for s in self.seeds], self.rngs, self.pcfg, self.space)
        loss, div = fit_fail(self.model, rows, objective, self.cfg, self.cfg.steps_per_t, self.pcfg, self.space,
                                   self.rngs)
        for m, ln in enumerate(self.lanes):
            ln.snaps.append(self.model.member_state(m))
            ln.div.append(div[m])
            self.advance(m, ln, rows)
        self.history.append({"t": t, **fields, "losses/surrogate": float(np.mean(loss)), self.div_key: float(np.mean(div))})
        return True

    def result(self) -> TrainResult:
        extra = self.extra()
        done = [ln.policy(self.pcfg, self.space, self.fmap, self.algo, **ext) for ln, ext in zip(self.lanes, extra)]
        close(self.seeds)
        return TrainResult([Trained(p, info, {"init": p0}) for (p, info), p0 in zip(done, self.starts)], self.history)

    def step(self, t: int) -> tuple[Rows, list[np.ndarray], Objective, dict[str, Any]] | None:
        """Step t's padded rows, the states continuous actions are drawn at, the objective and the
        history fields; None: nothing is left to fit."""
        raise NotImplementedError

    def advance(self, m: int, ln: RollIns, rows: Rows) -> None:
        """Advance seed ``m``'s live roll-ins by π_t (the ensemble's member ``m``)."""
        raise NotImplementedError

    def extra(self) -> list[dict[str, Any]]:
        """Per seed: the loss's own row fields."""
        raise NotImplementedError
