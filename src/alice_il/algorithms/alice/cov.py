"""ALICE-Cov's loss (Loss 1, the ratio-weighted BC loss) on the iterative schedule.

Per iterate i of each run (``iterative.py`` rolls it out):

    fit r̂ᵢ ≈ d_π̂ⁱ / d_π* between the visited states and the expert's states
    wᵢ ← r̂ᵢ(s*)**α, clipped, self-normalised, on every expert row (ESS logged)
    score π̂ⁱ for selection (held-out expert rows, weighted by its own wᵢ; its roll-out return)
    refit: W ← mean(w₀ … wᵢ)   — the average of all iterations' weighted losses
                                  Σⱼ mean_rows(wⱼ ℓ) / (i+1) = mean_rows(W ℓ)
           π̂ⁱ⁺¹ ← fit cov(base) with weights W, warm-started from π̂ⁱ (or afresh: ``warm_start``)

Every run is one member of a seed-batched fit (``fit_policies``); roll-outs and ratio fits are
per run. Selection rules (explicit, no hidden default behaviour):

* ``"val-weighted"`` (default, no reward access): lowest base loss on the run's held-out
  expert trajectories weighted by the iterate's own ratio weights — an importance-sampling
  estimate of the iterate's loss on its own state distribution.
* ``"val"``: lowest unweighted held-out loss (the BC criterion).
* ``"return"``: highest mean return of the iterate's roll-outs (needs reward access).
* ``"last"``: the final iterate.

Whatever the rule, the returns of every iterate's roll-outs are reported.

**α by validation** (``alpha_grid``): one run per candidate α and seed; all candidates of a seed
start from the same BC fit and use the same roll-out and ratio seeds, so a candidate is bit for
bit the run with that ``alpha`` alone; each seed returns the candidate whose returned iterate has
the lowest **criterion**: the base loss on the seed's held-out rows weighted by r̂^``alpha_eval``
of that iterate's own roll-out states — one fixed weighting for every candidate (with each
candidate's own α, α = 0 would be scored by the unweighted loss, systematically the smallest).
``alpha_selection="return"`` is a labelled diagnostic with reward access. The choice is per seed.

**Coverage gate** (``min_coverage``) and **refit on everything** (``refit_all``): ``cov_result.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.alice.cov_result import Evidence, refit_all, results
from alice_il.algorithms.alice.iterative import Run
from alice_il.algorithms.alice.losses import base, cov
from alice_il.algorithms.alice.ratio import (
    cov_weights,
    expert_rows,
    ratio_inputs,
    row_losses,
    trajectory_rows,
)
from alice_il.algorithms.api import Trained, TrainInputs, TrainResult
from alice_il.algorithms.fit import fit_policies, learners
from alice_il.density import WeightStats, weight_stats, weights
from alice_il.density.support import coverage
from alice_il.policies import LearnerPolicy
from alice_il.types import Trajectory

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_cov import IterativeConfig


@dataclass
class _Aggregate:
    """Each refitted iterate's ratio weights on every pool row, (runs, N), and the current one."""

    history: list[np.ndarray] = field(default_factory=list)
    current: np.ndarray | None = None
    iterate: int = -1  # the iterate ``current`` belongs to


class CovLoss:
    """ALICE-Cov on the iterative schedule (module docstring); never queries an expert."""

    rollout_stream = "cov-rollout"

    def __init__(self, task: TrainInputs, cfg: IterativeConfig) -> None:
        cfg.check()
        self.task, self.cfg = task, cfg
        self.episodes, self.iterations, self.record_states = cfg.episodes, cfg.iterations, cfg.ratio_on == "state"
        self.pcfg = cfg.bc.policy.resolved(task.space)
        self.rows = expert_rows(task.demos, task.seeds, self.pcfg, task.space, cfg.bc.val_fraction)
        self.pool = self.rows.pool
        self.ex_x = ratio_inputs(self.rows.obs, self.rows.states, self.rows.t, cfg, self.pcfg, task.space)
        # one run per (seed, candidate α), seed-major; without alpha_grid, one per seed
        self.evidence = [Evidence(m, a, np.flatnonzero(self.rows.member == m), self.pool.val_idx[m])
                         for m in range(len(task.seeds)) for a in cfg.alphas]
        self.loss = cov(base(self.pcfg, task.space))
        self.refit_cfg = cfg.bc.fit  # each refit has the BC budget
        self.W = _Aggregate()

    def start(self) -> tuple[list[int], list[LearnerPolicy]]:
        pool, task = self.pool, self.task
        start = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, task.seeds, self.pcfg, task.space,
                             self.cfg.bc.fit, progress=task.progress, desc="alice-cov: bc start")
        starts = learners(start)
        self.starts = [starts[ev.member] for ev in self.evidence]
        return [task.seeds[ev.member] for ev in self.evidence], list(self.starts)

    def visit(self, i: int, run: Run, policy: LearnerPolicy, trajs: list[Trajectory]) -> dict[str, Any]:
        """The iterate's ratio weights on every expert row of the run, its held-out losses and, at
        the BC start, the coverage of its roll-out states by the seed's demonstrations."""
        cfg, pool, ev = self.cfg, self.pool, self.evidence[run.index]
        if self.W.iterate != i:  # the iterate's first visited run
            self.W.iterate, self.W.current = i, np.zeros((len(self.evidence), len(pool.X)))
            if i < cfg.iterations:
                self.W.history.append(self.W.current)
        W_i = self.W.current
        assert W_i is not None
        lo, ls, lt = trajectory_rows(trajs)
        lx = ratio_inputs(lo, ls, lt, cfg, self.pcfg, self.task.space)
        W_i[run.index, ev.rows], ratio, st = cov_weights(lx, self.ex_x[ev.rows], replace(cfg, alpha=ev.alpha),
                                                         seed=streams.reset_seed(run.seed, "cov-ratio", i))
        crit = weights(ratio, alpha=cfg.alpha_eval, clip=cfg.clip, self_normalize=cfg.self_normalize) \
            if cfg.alpha_grid is not None else None
        _record(ev, st, policy, pool, W_i[run.index], crit)
        if i == 0 and ev.alpha == cfg.alphas[0] and len(ev.val):  # a seed's candidates share the BC start
            ev.coverage = coverage(lx, self.ex_x[pool.train_idx[ev.member]], self.ex_x[ev.val])
        return _history_fields(ev, st, len(lx), cfg.alpha_grid is not None)

    def retire(self, i: int) -> list[int]:
        """After the BC start's visits: the runs of every seed the coverage gate closes (the seed
        returns its BC start, ``cov_result.results``) whose refits would be fitted. A run whose
        refits are its BC start again (``is_start``: α = 0 from scratch) continues: it costs
        roll-outs only, and they keep the seed's per-iterate record."""
        if i != 0 or not self.W.history:
            return []
        closed = {ev.member for ev in self.evidence if ev.coverage < self.cfg.min_coverage}  # NaN: never
        out = [r for r, ev in enumerate(self.evidence) if ev.member in closed and not self.is_start(r, self.W.history[0])]
        for r in out:
            self.evidence[r].retired = True
        return out

    def is_start(self, r: int, W: np.ndarray) -> bool:
        """Whether run ``r``'s refit with the aggregated weights ``W`` is its BC start bit for bit: a
        fit from scratch (no warm start) of the BC settings, the same rows, seed and initialisation,
        every weight of the seed's rows exactly 1 (the cov loss times 1 is the base loss)."""
        return not self.cfg.warm_start and self.refit_cfg == self.cfg.bc.fit \
            and bool(np.all(W[r, self.evidence[r].rows] == 1.0))

    def refit(self, i: int, policies: list[LearnerPolicy], history: list[dict[str, Any]]) -> list[LearnerPolicy]:
        """Iterate i + 1 of the runs not retired, fitted in one batch, except where it is the BC start
        (``is_start``: reused); a retired run keeps its last iterate."""
        # the aggregate of all iterations' weighted losses: Σⱼ mean_rows(wⱼ ℓ) / (i+1) = mean_rows(W ℓ)
        pool, ev = self.pool, self.evidence
        W = np.mean(self.W.history, axis=0)
        out = list(policies)
        todo = []
        for r, e in enumerate(ev):
            if e.retired:
                continue
            if self.is_start(r, W):
                out[r] = self.starts[r]
            else:
                todo.append(r)
        if todo:
            fit = fit_policies(pool.X, pool.Y, [pool.train_idx[ev[r].member] for r in todo],
                               [pool.val_idx[ev[r].member] for r in todo], [self.task.seeds[ev[r].member] for r in todo],
                               self.pcfg, self.task.space, self.refit_cfg, weights=W[todo],
                               init=[policies[r] for r in todo] if self.cfg.warm_start else None, loss=self.loss,
                               progress=self.task.progress, desc=f"alice-cov: refit {i + 1}")
            for r, p in zip(todo, learners(fit)):
                out[r] = p
        return out

    def result(self, runs: list[Run], iterates: list[list[LearnerPolicy]], history: list[dict[str, Any]]) -> TrainResult:
        pool, W_hist = self.pool, self.W.history
        W_last = np.mean(W_hist, axis=0) if W_hist else np.ones((len(runs), len(pool.X)))
        for r, ev in enumerate(self.evidence):  # a retired run: the weights of the iterates it aggregated
            if ev.retired:
                W_last[r] = np.mean(W_hist[:len(ev.stats)], axis=0)[r]
        aggs = [weight_stats(W_last[r, pool.train_idx[ev.member]]) for r, ev in enumerate(self.evidence)]
        policies, infos, also, picks = results(self.evidence, runs, iterates, aggs, self.cfg)
        if self.cfg.refit_all:
            policies = refit_all(picks, W_hist, pool, self.task, self.pcfg, self.cfg, self.refit_cfg, self.loss, policies)
        return TrainResult([Trained(p, info, a) for p, info, a in zip(policies, infos, also)], history)


def _history_fields(ev: Evidence, st: WeightStats, n_learner: int, grid: bool) -> dict[str, Any]:
    row = {"losses/val": ev.val_u[-1], "losses/val_weighted": ev.val_w[-1], "weights/ess": st.ess,
           "weights/ess_fraction": st.ess_fraction, "weights/max": st.max_weight, "ratio/mean_on_expert": st.mean_ratio,
           "charts/learner_states": n_learner}
    if grid:
        row |= {"alpha": ev.alpha, "losses/val_criterion": ev.val_c[-1]}
    return row


def _record(ev: Evidence, st: WeightStats, policy: LearnerPolicy, pool: Any, w: np.ndarray,
            w_crit: np.ndarray | None) -> None:
    """Add an iterate's evidence to its run: held-out loss unweighted and weighted by the iterate's
    own ratio weights ``w`` (on every pool row), weight statistics, and with ``w_crit`` (on the
    run's rows) the α-selection criterion."""
    v = ev.val
    lv = row_losses(policy, pool.X[v], pool.Y[v])
    ev.val_u.append(float(lv.mean()) if len(v) else math.nan)
    ev.val_w.append(float((lv * w[v]).sum() / w[v].sum()) if len(v) else math.nan)
    if w_crit is not None:
        wc = np.zeros(len(pool.X))
        wc[ev.rows] = w_crit
        ev.val_c.append(float((lv * wc[v]).sum() / wc[v].sum()) if len(v) else math.nan)
    ev.stats.append(st)
