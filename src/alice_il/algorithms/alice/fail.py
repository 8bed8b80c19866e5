"""ALICE-FAIL's loss (Loss 2) on the two schedules: match the learner's next-state distribution
through the simulator to the expert's, with a closed-form MMD adversary (``fail_loss.Pooled``).

    d_t(π) = MMD( E_{s~ρ_t} Σ_a π(a|s) δ_{s'_a},  ρ*_{t+1} )   learner roll-in states s_t vs the
                                                              expert's states at t + 1

*Iterative* (``FailLoss``): time is split into ``TIME_BUCKETS`` equal buckets and the loss is
Σ_b (n_b / n) d_b over the aggregated roll-in states D = D_1 ∪ … ∪ D_i; with the state–action
adversary the expert side is its consecutive (next state, next action) pairs and the learner's
the policy's action at every next state. *Forward* (``FailSteps``, as FAIL): π_t is fitted on the
learner roll-in states at t, warm-started from π_{t−1}; roll-ins advance by the greedy action of
π_t through the cached next states, so the whole sweep costs O(T) simulator steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from alice_il.algorithms.alice.fail_base import FailIterative, FailStages
from alice_il.algorithms.alice.fail_fit import member_features, next_features, pad
from alice_il.algorithms.alice.fail_loss import TIME_BUCKETS, Objective, Pooled, Rows, bucket, kernel_next
from alice_il.algorithms.alice.fail_score import expert_embeddings, next_pairs
from alice_il.algorithms.alice.fail_seed import RollIns, SeedState
from alice_il.algorithms.alice.mmd import FeatureMap
from alice_il.algorithms.alice.nextstate import Next
from alice_il.algorithms.alice.ratio import trajectory_rows
from alice_il.algorithms.api import TrainInputs
from alice_il.policies import LearnerPolicy
from alice_il.types import Trajectory, previous_actions

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_fail import FAILConfig


class FailLoss(FailIterative):
    """Loss 2 on the iterative schedule: refits on the aggregated roll-in states D."""

    algo, div_key, stream = "alice-fail", "losses/fail_mmd2", 1
    cfg: FAILConfig

    def __init__(self, task: TrainInputs, cfg: FAILConfig, start: list[LearnerPolicy]) -> None:
        super().__init__(task, cfg, start)
        fmap, seeds, horizon = self.fmap, self.seeds, self.horizon
        mu_e, has_e, self.joint_e = expert_embeddings(fmap, [s.expert_z for s in seeds], [s.expert_t for s in seeds],
                                                      horizon, TIME_BUCKETS)
        if cfg.adversary == "state-action":
            pairs = [next_pairs(trajs) for trajs in task.demos]
            mu_e, has_e, _ = expert_embeddings(fmap, [z for z, _, _ in pairs], [t for _, _, t in pairs], horizon,
                                               TIME_BUCKETS, [a for _, a, _ in pairs], task.space.n_actions)
        self.objective = Pooled(fmap, mu_e, has_e, "mmd")

    def aggregate(self, i: int, s: SeedState, trajs: list[Trajectory]) -> dict[str, Any]:
        """Add a roll-out's states to the seed's D: policy inputs, simulator states (to resample
        continuous actions), time buckets and, discrete, the next states under every action (with the
        state–action adversary also the policy's inputs there)."""
        cfg, pcfg, space = self.cfg, self.pcfg, self.space
        obs, states, t = trajectory_rows(trajs)
        assert states is not None
        prev = np.concatenate([previous_actions(tr.acts, pcfg.history) for tr in trajs])
        s.aggregate(x=member_features(obs, prev, pcfg, space, s.start), states=states, g=bucket(t, self.horizon, TIME_BUCKETS))
        if space.discrete:
            nx = s.sim.enumerate(states)
            s.aggregate(z=kernel_next(nx))
            if cfg.adversary == "state-action":
                xn, live = next_features(nx, prev, pcfg, space, s.start)
                s.aggregate(xn=xn, live=live)
        return {}

    def train_rows(self) -> tuple[Rows, Sequence[np.ndarray]]:
        """Every seed's D as padded rows (continuous: the actions are drawn next)."""
        seeds, discrete = self.seeds, self.space.discrete
        pairs = "xn" in seeds[0].data
        rows = Rows(x=pad([s.aggregated("x") for s in seeds]),
                    z=pad([s.aggregated("z") for s in seeds]) if discrete else torch.zeros(0),
                    n=np.array([len(s.aggregated("states")) for s in seeds]),
                    g=pad([s.aggregated("g") for s in seeds], torch.int64),
                    xn=pad([s.aggregated("xn") for s in seeds]) if pairs else None,
                    live=pad([s.aggregated("live") for s in seeds]) if pairs else None)
        return rows, [s.aggregated("states") for s in seeds]

    def extra(self) -> list[dict[str, Any]]:
        return [{"sim_cache_hits": s.sim.hits} for s in self.seeds]


class FailSteps(FailStages):
    """Loss 2 on the forward schedule: π_t on the live roll-in states at t against the expert's
    states at t + 1 (one time bucket); stops when no roll-in is alive or no seed has expert rows."""

    algo, div_key, stream = "alice-fail", "losses/fail_mmd2", 2

    def step(self, t: int) -> tuple[Rows, list[np.ndarray], Objective, dict[str, Any]] | None:
        pcfg, space = self.pcfg, self.space
        exp_z = [s.expert_z[s.expert_t == t] for s in self.seeds]
        n_alive = np.array([ln.alive.sum() for ln in self.lanes])
        if n_alive.max() == 0 or all(len(z) == 0 for z in exp_z):
            return None
        self.live = [np.flatnonzero(ln.alive) for ln in self.lanes]
        xs, zs, self.nxs = [], [], []
        for ln, ii in zip(self.lanes, self.live):
            xs.append(member_features(ln.obs[ii], ln.prev[ii], pcfg, space, ln.member.start))
            nx: Next | None = ln.member.sim.enumerate(ln.states[ii]) if space.discrete else None
            if nx is not None:
                zs.append(kernel_next(nx))
            self.nxs.append(nx)
        n = np.array([len(ii) for ii in self.live], dtype=np.int64)
        rows = Rows(x=pad(xs), z=pad(zs) if space.discrete else torch.zeros(0), n=n,
                    g=torch.zeros((len(self.lanes), max(int(n.max()), 1)), dtype=torch.int64))
        mu_e, has_e = _step_expert(self.fmap, exp_z)
        # seeds without learner rows or expert rows at t keep their policy (zero loss)
        objective = Pooled(self.fmap, mu_e, has_e & torch.from_numpy(n_alive > 1)[:, None], "mmd")
        states = [ln.states[ii] for ln, ii in zip(self.lanes, self.live)]
        return rows, states, objective, {"alive_mean": float(n_alive.mean())}

    def advance(self, m: int, ln: RollIns, rows: Rows) -> None:
        ii = self.live[m]
        if len(ii):
            with torch.no_grad():
                out = self.model.member_forward(m, rows.x[m, : len(ii)])
            ln.advance(out, self.nxs[m], ii, self.pcfg, self.space)

    def extra(self) -> list[dict[str, Any]]:
        return [{} for _ in self.lanes]


def _step_expert(fmap: FeatureMap, exp_z: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """The expert's embedding at t + 1 per seed (S, 1, D), and which seeds have expert rows there."""
    S = len(exp_z)
    mu_e = torch.zeros(S, 1, fmap.dim)
    has_e = torch.zeros(S, 1, dtype=torch.bool)
    for m, z in enumerate(exp_z):
        if len(z):
            mu_e[m, 0] = fmap(torch.from_numpy(z).expand(S, -1, -1))[m].mean(0)
            has_e[m, 0] = True
    return mu_e, has_e
