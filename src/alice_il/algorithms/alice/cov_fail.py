"""ALICE-Cov-FAIL's loss (Loss 3) on the two schedules: the density-ratio-weighted per-state IPM
from the expert's states (``fail_loss.PerState``).

Reset the simulator to the *expert's* recorded state s*, compare the learner's next-state
distribution with the next state under the expert's label a*, and weight by the state-level
density ratio r̂(s*) = d_π̂(s*)/d_π*(s*) (``ratio.cov_weights``):

    ℓ = Σ_i r̂(s*_i) ℓ_ipm(s*_i) / Σ_i r̂(s*_i),   ℓ_ipm(s) = max_f E_{a~π(s)} f(s'_a) − f(s'_{a*}),

with one closed-form witness per state (f_i = e(s*_i) − φ(s'_{a*_i})). Next states from the
expert's states are computed once per fit. *Iterative* (``CovFailLoss``): each iteration refits
the ratio between the aggregated learner roll-in states and the expert states; the iterate is
chosen as ALICE-FAIL's. *Forward* (``CovFailSteps``): π_t is fitted on the expert rows of steps
t ± w, weighted by one ratio with the step as a feature; roll-ins advance by π_t's greedy (mean)
action.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.algorithms.alice.fail_base import FailIterative, FailStages
from alice_il.algorithms.alice.fail_fit import member_features, pad
from alice_il.algorithms.alice.fail_loss import TIME_BUCKETS, Objective, PerState, Rows, kernel_next
from alice_il.algorithms.alice.fail_score import expert_embeddings
from alice_il.algorithms.alice.fail_seed import RollIns, SeedState
from alice_il.algorithms.alice.ratio import cov_weights, ratio_inputs, trajectory_rows
from alice_il.algorithms.api import TrainInputs
from alice_il.envs import Space
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig
from alice_il.types import Trajectory, flatten

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_cov_fail import CovFAILConfig

#: Forward: fewer roll-in states than this in step t's window: uniform weights at t.
MIN_LEARNER = 10


class CovFailLoss(FailIterative):
    """Loss 3 on the iterative schedule: refits on the expert rows, weighted by the latest ratio
    between the aggregated roll-in states and the expert's."""

    algo, div_key, stream = "alice-cov-fail", "losses/cov_fail_ipm", 3
    cfg: CovFAILConfig

    def __init__(self, task: TrainInputs, cfg: CovFAILConfig, start: list[LearnerPolicy]) -> None:
        super().__init__(task, cfg, start)
        _, _, self.joint_e = expert_embeddings(self.fmap, [s.expert_z for s in self.seeds],
                                               [s.expert_t for s in self.seeds], self.horizon, TIME_BUCKETS)
        self.rows, self.experts = _expert_rows(task.demos, self.seeds, cfg, self.pcfg, task.space)
        self.objective = PerState(self.fmap, "mmd")

    def aggregate(self, i: int, s: SeedState, trajs: list[Trajectory]) -> dict[str, Any]:
        return self.experts[s.index].reweigh(i, trajs, self.cfg, self.pcfg, self.space)

    def train_rows(self) -> tuple[Rows, Sequence[np.ndarray]]:
        return self.rows._replace(w=_weights(self.experts, self.rows)), [ex.states for ex in self.experts]

    def extra(self) -> list[dict[str, Any]]:
        return [{"ess": float(ex.ess_fraction[-1] * len(ex.states)) if self.iterations else None,
                 "iterate_ess_fraction": [float(x) for x in ex.ess_fraction]} for ex in self.experts]


class CovFailSteps(FailStages):
    """Loss 3 on the forward schedule: π_t on the ratio-weighted per-state IPM of the expert rows of
    steps t ± w (``window``)."""

    algo, div_key, stream = "alice-cov-fail", "losses/cov_fail_ipm", 4
    cfg: CovFAILConfig

    def __init__(self, task: TrainInputs, cfg: CovFAILConfig, start: list[LearnerPolicy]) -> None:
        super().__init__(task, cfg, start)
        self.rows, self.experts = _expert_rows(task.demos, self.seeds, cfg, self.pcfg, task.space)
        self.objective = PerState(self.fmap, "mmd")

    def start(self) -> tuple[int, int]:
        out = super().start()
        self.weighting = [_Lane(ex, ro) for ex, ro in zip(self.experts, self.lanes)]
        return out

    def step(self, t: int) -> tuple[Rows, list[np.ndarray], Objective, dict[str, Any]] | None:
        cfg = self.cfg
        sel = [np.flatnonzero(np.abs(ln.expert.t - t) <= cfg.window) for ln in self.weighting]
        alive = [int(ln.rollins.alive.sum()) for ln in self.weighting]
        w = [ln.step_weights(t, self.model, ii, cfg, self.pcfg, self.space) for ln, ii in zip(self.weighting, sel)]
        states = [ln.expert.states[ii] for ln, ii in zip(self.weighting, sel)]
        return _step_rows(self.rows, sel, w, self.space), states, self.objective, {"alive_mean": float(np.mean(alive))}

    def advance(self, m: int, ln: RollIns, rows: Rows) -> None:
        live = np.flatnonzero(ln.alive)
        if len(live):
            x = member_features(ln.obs[live], ln.prev[live], self.pcfg, self.space, ln.member.start)
            with torch.no_grad():
                ln.advance(self.model.member_forward(m, torch.from_numpy(x)), None, live, self.pcfg, self.space)

    def extra(self) -> list[dict[str, Any]]:
        return [ln.info() for ln in self.weighting]


@dataclass
class _ExpertSide:
    """A member's expert rows as Loss 3 needs them beyond the padded rows: their simulator states
    (to redraw continuous actions) and ratio inputs, the learner's aggregated ratio inputs, and
    each iteration's ratio weights."""

    member: SeedState
    states: np.ndarray  # (n, ds)
    ratio_x: np.ndarray  # (n, d) ratio inputs of the expert rows
    t: np.ndarray  # (n,) the time step of each expert row
    learner_x: list[np.ndarray] = field(default_factory=list)  # per iteration: the roll-outs' ratio inputs
    w: np.ndarray | None = None  # the latest ratio weights on the expert rows
    ess_fraction: list[float] = field(default_factory=list)  # per iteration

    def reweigh(self, i: int, trajs: list[Trajectory], cfg: CovFAILConfig, pcfg: PolicyConfig,
                space: Space) -> dict[str, Any]:
        """Aggregate a roll-out's states and refit the ratio → weights; returns the history fields."""
        lo, ls, lt = trajectory_rows(trajs)
        self.learner_x.append(ratio_inputs(lo, ls, lt, cfg, pcfg, space))
        self.w, _, st = cov_weights(np.concatenate(self.learner_x), self.ratio_x, cfg,
                                    seed=streams.reset_seed(self.member.seed, "cov-ratio", i))
        self.ess_fraction.append(st.ess_fraction)
        return {"weights/ess": st.ess, "weights/ess_fraction": st.ess_fraction, "weights/max": st.max_weight}




def _expert_rows(demo_sets: Sequence[list[Trajectory]], members: Sequence[SeedState], cfg: CovFAILConfig,
                 pcfg: PolicyConfig, space: Space) -> tuple[Rows, list[_ExpertSide]]:
    """The expert rows of every member: s*, the next states under every action (discrete) and,
    as the target, under a*; padded, with uniform weights until the first ratio fit."""
    xs, zs, tgts, experts = [], [], [], []
    for trajs, mem in zip(demo_sets, members):
        tx = flatten(trajs, history=pcfg.history)
        assert tx.states is not None
        xs.append(member_features(tx.obs, tx.prev_acts, pcfg, space, mem.start))
        experts.append(_ExpertSide(mem, tx.states, ratio_inputs(tx.obs, tx.states, tx.t, cfg, pcfg, space), tx.t))
        if space.discrete:
            z = kernel_next(mem.sim.enumerate(tx.states))
            zs.append(z)
            tgts.append(z[np.arange(len(z)), tx.labels])
        else:
            tgts.append(kernel_next(mem.sim.step(tx.states, tx.labels[:, None]))[:, 0])
    n = np.array([len(x) for x in xs])
    rows = Rows(x=pad(xs), z=pad(zs) if space.discrete else torch.zeros(0), n=n, target=pad(tgts),
                w=torch.ones((len(xs), int(n.max()))))
    return rows, experts


def _weights(experts: Sequence[_ExpertSide], rows: Rows) -> torch.Tensor:
    """The latest ratio weights of every member's expert rows, padded (S, N)."""
    W = np.zeros((len(experts), int(rows.n.max())), dtype=np.float32)
    for m, ex in enumerate(experts):
        W[m, : rows.n[m]] = ex.w
    return torch.from_numpy(W)




@dataclass
class _Lane:
    """One seed of forward ALICE-Cov-FAIL beside its roll-ins (advanced in lock-step by π_0 … π_{t−1}):
    its expert side, the ratio inputs of the roll-in states of every step so far, and the evidence."""

    expert: _ExpertSide
    rollins: RollIns
    seen: list[np.ndarray] = field(default_factory=list)  # per step: ratio inputs of the live roll-in states
    ess_fraction: list[float] = field(default_factory=list)  # per reweighted step
    uniform: int = 0  # steps with too few roll-in states in the window: uniform weights
    kept: int = 0  # steps with no expert rows in the window: π_{t−1} kept

    def step_weights(self, t: int, model: EnsembleMLP, rows: np.ndarray, cfg: CovFAILConfig, pcfg: PolicyConfig,
                space: Space) -> np.ndarray:
        """Step t's weights r̂(s*, τ)**α on its expert ``rows`` (window t ± w): one ratio with the step τ
        as a feature, between the roll-in states of τ ∈ [t − w, t] (π_0 … π_{τ−1}), τ ∈ (t, t + w]
        (continued by π_{t−1}, as ALICE-Cov forward rolls in steps not trained yet) and the rows."""
        ro, w = self.rollins, cfg.window
        self.seen.append(self._inputs(ro, np.flatnonzero(ro.alive), t, cfg, pcfg, space))
        if len(rows) == 0:
            self.kept += 1
            return np.zeros(0)
        lx = [(x, t - k) for k, x in enumerate(reversed(self.seen[max(0, t - w):]))]
        lx += _lookahead(ro, model, self.expert.member.index, w, t, cfg, pcfg, space)
        if sum(len(x) for x, _ in lx) < MIN_LEARNER or len(rows) < 2:
            self.uniform += 1
            return np.ones(len(rows))
        span = float(2 * w + 1)
        lxt = np.concatenate([np.concatenate([x, np.full((len(x), 1), (tau - t + w) / span)], 1) for x, tau in lx if len(x)])
        ext = np.concatenate([self.expert.ratio_x[rows], ((self.expert.t[rows] - t + w) / span)[:, None]], 1)
        wt, _, st = cov_weights(lxt, ext, cfg, seed=streams.reset_seed(self.expert.member.seed, "cov-ratio", 1, t))
        self.ess_fraction.append(st.ess_fraction)
        return wt

    @staticmethod
    def _inputs(ro: RollIns, live: np.ndarray, t: int, cfg: CovFAILConfig, pcfg: PolicyConfig,
                space: Space) -> np.ndarray:
        return ratio_inputs(ro.obs[live], ro.states[live], np.full(len(live), t), cfg, pcfg, space)

    def info(self) -> dict[str, Any]:
        ess = self.ess_fraction
        return {"ess_fraction": float(np.mean(ess)) if ess else None, "ess_fraction_min": float(np.min(ess)) if ess else None,
                "uniform_steps": self.uniform, "kept_steps": self.kept}


def _lookahead(ro: RollIns, model: EnsembleMLP, m: int, steps: int, t: int, cfg: CovFAILConfig, pcfg: PolicyConfig,
               space: Space) -> list[tuple[np.ndarray, int]]:
    """Ratio inputs of the roll-in states at t + 1 … t + ``steps``, continuing copies of the live roll-ins
    by member ``m``'s current policy (π_{t−1}) through the one-step simulator."""
    ahead = RollIns(ro.member, ro.states.copy(), ro.obs.copy(), ro.prev.copy(), ro.alive.copy())
    out: list[tuple[np.ndarray, int]] = []
    for k in range(1, steps + 1):
        live = np.flatnonzero(ahead.alive)
        if not len(live):
            break
        x = member_features(ahead.obs[live], ahead.prev[live], pcfg, space, ro.member.start)
        with torch.no_grad():
            act = model.member_forward(m, torch.from_numpy(x))
        ahead.advance(act, None, live, pcfg, space)
        live = np.flatnonzero(ahead.alive)
        out.append((_Lane._inputs(ahead, live, t + k, cfg, pcfg, space), t + k))
    return out


def _step_rows(rows: Rows, sel: Sequence[np.ndarray], w: Sequence[np.ndarray], space: Space) -> Rows:
    """The expert rows ``sel[m]`` of every member (step t's window) with their weights, padded."""

    def take(x: torch.Tensor) -> torch.Tensor:
        return pad([x[m, torch.from_numpy(i)].numpy() for m, i in enumerate(sel)], x.dtype)

    assert rows.target is not None
    return Rows(x=take(rows.x), z=take(rows.z) if space.discrete else torch.zeros(0), n=np.array([len(i) for i in sel]),
                target=take(rows.target), w=pad([np.asarray(x, dtype=np.float32) for x in w]))
