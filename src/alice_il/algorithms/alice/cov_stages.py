"""ALICE-Cov's loss (Loss 1) on the forward schedule: one policy π_t per time step.

    π_{-1} ← BC on all demonstrations
    per stage t0 … t1−1:
        roll in π_0 … π_{t0−1} in the simulator to sample the learner's states at t
        r̂_t ≈ d_π̂^t / d_π*^t, fitted between learner states at t and expert states at t
        π_t ← fit cov(base) on the expert rows at t, weights r̂_t(s*)**α, warm start π_{t0−1}

**Window** ``w``: both samples of step t pool the steps t−w … t+w (expert rows and learner
roll-in states alike), because a single step holds only one row per trajectory.

**Blocks** ``B`` (the schedule's stages): the steps t0 … t0+B−1 of a block are fitted together as
one ensemble of seeds × B members; inside a block the roll-in uses π_{t0−1} for the steps not
trained yet, and every member warm-starts from π_{t0−1}. One ratio classifier per block and
seed, fitted on the block's window (t0−w … t0+B−1+w) with the time step as an extra feature,
gives r̂(s, t) for every step of the block; step t's weights are r̂(s*, t)**α on its own expert
rows, clipped and self-normalised per step (so the per-step normalising constant cancels).
``block=1`` is exact forward training; larger blocks trade that exactness for fewer, wider
fits and fewer, better-fed ratio fits.

**Cost is linear in T**: each block resumes the learner's roll-ins from simulator checkpoints
taken at the start of the previous block (``rollout(start=…)``), so every stage steps the
simulator about 2B + w times per roll-in episode, and every stage runs ``steps_per_t``
gradient steps — T/B stages in all. Roll-ins that fail (terminate) before t are simply absent
from d_π̂^t. A step with too few learner states (``min_learner``) gets uniform weights there
(BC at t); a step with no expert rows in its window keeps π_{t−1}.

The result is an ``alice_il.policies.nonstationary.TimeIndexedPolicy`` (steps ≥ T use π_{T−1}).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.alice.losses import base, cov
from alice_il.algorithms.alice.ratio import ExpertRows, cov_weights, expert_rows, ratio_inputs
from alice_il.algorithms.api import Trained, TrainInputs, TrainResult
from alice_il.algorithms.bc import Pool
from alice_il.algorithms.fit import fit_policies, learners
from alice_il.data import rollout
from alice_il.density import weight_stats, weights
from alice_il.policies import LearnerPolicy
from alice_il.policies.nonstationary import TimeIndexedPolicy
from alice_il.types import Policy, Trajectory

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_cov import ForwardConfig


class CovStages:
    """ALICE-Cov on the forward schedule (module docstring); never queries an expert."""

    def __init__(self, task: TrainInputs, cfg: ForwardConfig) -> None:
        cfg.check()
        self.task, self.cfg = task, cfg
        self.pcfg = cfg.bc.policy.resolved(task.space)
        self.rows = expert_rows(task.demos, task.seeds, self.pcfg, task.space, cfg.bc.val_fraction)
        self.pool = self.rows.pool
        self.ex_x = ratio_inputs(self.rows.obs, self.rows.states, self.rows.t, cfg, self.pcfg, task.space)
        self.is_train, self.is_val = _masks(self.pool)
        self.loss = cov(base(self.pcfg, task.space))
        self.fcfg = replace(cfg.bc.fit, steps=cfg.steps_per_t, eval_every=min(cfg.eval_every, cfg.steps_per_t))
        self.lanes: list[_Lane] = []
        self.history: list[dict[str, Any]] = []
        self.t_ck = 0
        self.horizon = cfg.horizon or self.rows.horizon

    def start(self) -> tuple[int, int]:
        task, pool = self.task, self.pool
        bc = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, task.seeds, self.pcfg, task.space, self.cfg.bc.fit,
                          progress=task.progress, desc="alice-cov: bc start")
        self.lanes = [_Lane(m, s, p) for m, (s, p) in enumerate(zip(task.seeds, learners(bc)))]
        return self.horizon, self.cfg.block

    def stage(self, t0: int, t1: int) -> bool:
        """Roll in every lane to the stage's end, fit the stage's (lane, step) members in one batch."""
        cfg, rows, pool, task = self.cfg, self.rows, self.pool, self.task
        w = cfg.window
        window = np.flatnonzero((rows.t >= t0 - w) & (rows.t < t1 + w))
        where = np.full(len(pool.X), -1, dtype=np.int64)
        where[window] = np.arange(len(window))
        stage = _Stage(t0, t1, min(t1 + w, self.horizon), window, where)
        fits: list[_Fit] = []
        for lane in self.lanes:
            lo, ls, lt = _stage_rollin(lane, task.env_id, cfg, stage, self.t_ck, self.pcfg.history, task.env_kwargs)
            lx = ratio_inputs(lo, ls, lt, cfg, self.pcfg, task.space) if len(lt) else np.zeros((0, self.ex_x.shape[1]))
            fits += _member_fits(lane, stage, lx, lt, self.ex_x, rows, self.is_train, self.is_val, cfg, self.history)
        fitted: dict[tuple[int, int], LearnerPolicy] = {}
        if fits:
            res = fit_policies(pool.X[window], pool.Y[window], [f.train for f in fits], [f.val for f in fits],
                               [f.seed for f in fits], self.pcfg, task.space, self.fcfg,
                               weights=np.stack([f.weights for f in fits]), init=[f.init for f in fits], loss=self.loss,
                               progress=False)
            fitted = dict(zip([f.key for f in fits], learners(res)))
        for lane in self.lanes:
            for t in range(t0, t1):
                lane.pis.append(fitted.get((lane.index, t), lane.last))
        self.t_ck = t0
        return True

    def result(self) -> TrainResult:
        infos = [lane.info(self.horizon) for lane in self.lanes]
        out = [TimeIndexedPolicy.from_policies(lane.pis, info={"algo": "alice-cov", **info})
               for lane, info in zip(self.lanes, infos)]
        return TrainResult([Trained(p, info) for p, info in zip(out, infos)], self.history)


def rollin_seed(seed: int) -> int:
    """Reset seeds of forward roll-ins: disjoint from demonstration, evaluation and iterative seeds."""
    return streams.reset_seed(seed, "forward-rollin")


Checkpoint = tuple[np.ndarray, int, np.ndarray]  # (simulator state, t, previous actions)


def _rollin(
    env_id: str, policy: Policy, seed: int, episodes: int, checkpoints: list[Checkpoint] | None, t_ck: int,
    t_end: int, t_next: int, history: int, env_kwargs: dict[str, Any] | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Checkpoint], int]:
    """Roll ``policy`` from the checkpoints at ``t_ck`` (fresh resets if None) up to ``t_end``.

    Returns the visited (obs, states, t) and new checkpoints at ``t_next`` for the roll-ins
    still alive there, and the number of env steps taken.
    """
    if checkpoints is not None and not checkpoints:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0, dtype=np.int64), [], 0
    n = episodes if checkpoints is None else len(checkpoints)
    ck = checkpoints
    trajs: list[Trajectory] = rollout(
        env_id, policy, n, seed=seed, env_kwargs=env_kwargs, record_states=True, max_steps=t_end - t_ck,
        start=None if ck is None else (lambda i: ck[i]),
    )
    obs = np.concatenate([tr.obs[:-1] for tr in trajs])
    states = np.concatenate([tr.states[:-1] for tr in trajs])  # type: ignore[index]
    t = np.concatenate([t_ck + np.arange(len(tr), dtype=np.int64) for tr in trajs])
    d = t_next - t_ck
    new: list[Checkpoint] = []
    for i, tr in enumerate(trajs):
        if len(tr) > d or (len(tr) == d and not tr.terminated):
            old = np.zeros((history,) + tr.acts.shape[1:], dtype=tr.acts.dtype) if ck is None else ck[i][2]
            prev = np.concatenate([tr.acts[:d][::-1], old])[:history] if history else old
            assert tr.states is not None
            new.append((tr.states[d], t_next, prev))
    return obs, states, t, new, sum(len(tr) for tr in trajs)


@dataclass
class _Lane:
    """One seed on the forward schedule: its BC start, the per-step policies fitted so far, its
    roll-in checkpoints and the logged evidence (ESS and max weight per reweighted step, counts)."""

    index: int
    seed: int
    bc: LearnerPolicy
    pis: list[LearnerPolicy] = field(default_factory=list)  # π_0 … π_{t−1}
    checkpoints: list[Checkpoint] | None = None  # roll-ins alive at the current stage's start (None: reset)
    ess_frac: list[float] = field(default_factory=list)
    ess_abs: list[float] = field(default_factory=list)
    max_w: list[float] = field(default_factory=list)
    alive_at: list[int] = field(default_factory=list)  # per stage: roll-ins alive at its start
    uniform: int = 0  # steps with too few learner states: uniform weights (BC at t)
    kept: int = 0  # steps with no expert training rows: π_{t−1} kept
    env_steps: int = 0

    @property
    def last(self) -> LearnerPolicy:
        """π_{t−1} (the BC start before the first step)."""
        return self.pis[-1] if self.pis else self.bc

    def info(self, horizon: int) -> dict[str, Any]:
        def stat(f: Any, xs: list[float]) -> float:
            return float(f(xs)) if xs else float("nan")

        return {"expert_queries": 0, "variant": "forward", "horizon": horizon,
                "ess": stat(np.mean, self.ess_abs),  # mean over steps
                "ess_fraction": stat(np.mean, self.ess_frac), "ess_fraction_min": stat(np.min, self.ess_frac),
                "max_weight": stat(np.max, self.max_w), "uniform_steps": int(self.uniform), "kept_steps": int(self.kept),
                "rollin_alive": [int(a) for a in self.alive_at], "env_steps": int(self.env_steps)}


class _Fit(NamedTuple):
    """One (member, step) fit of a stage: its key, weights on the stage rows, train / val rows, warm start, seed."""

    key: tuple[int, int]
    weights: np.ndarray
    train: np.ndarray
    val: np.ndarray
    init: LearnerPolicy
    seed: int


class _Stage(NamedTuple):
    """The steps t0 … t1−1 fitted together, the roll-in horizon t_end, and the stage's expert rows
    (``rows``: pool indices of the window t0−w … t1+w−1; ``where``: pool index -> stage index)."""

    t0: int
    t1: int
    t_end: int
    rows: np.ndarray
    where: np.ndarray


def _masks(pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """Per pool row: is it a training row, is it a validation row."""
    is_train = np.zeros(len(pool.X), dtype=bool)
    is_train[np.concatenate(pool.train_idx)] = True
    is_val = np.zeros(len(pool.X), dtype=bool)
    if any(len(v) for v in pool.val_idx):
        is_val[np.concatenate(pool.val_idx)] = True
    return is_train, is_val


def _stage_rollin(mem: _Lane, env_id: str, cfg: ForwardConfig, stage: _Stage, t_ck: int, history: int,
                  env_kwargs: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll the member's π_0 … π_{t0−1} (the BC start for later steps) from its checkpoints at
    ``t_ck`` to the stage's end; keeps the new checkpoints at t0; returns the visited (obs, states, t)."""
    pol: Policy = TimeIndexedPolicy.from_policies(mem.pis) if mem.pis else mem.bc
    lo, ls, lt, mem.checkpoints, n_steps = _rollin(env_id, pol, rollin_seed(mem.seed), cfg.episodes, mem.checkpoints,
                                                   t_ck, stage.t_end, stage.t0, history, env_kwargs)
    mem.env_steps += n_steps
    mem.alive_at.append(len(mem.checkpoints))
    return lo, ls, lt


def _member_fits(mem: _Lane, stage: _Stage, lx: np.ndarray, lt: np.ndarray, ex_x: np.ndarray, rows: ExpertRows,
                 is_train: np.ndarray, is_val: np.ndarray, cfg: ForwardConfig, history: list[dict[str, Any]]) -> list[_Fit]:
    """The member's fits of a stage: one per step with expert training rows in its window, weighted
    by the block's ratio r̂(s*, t)**α (uniform with too few learner states); logs each step's weights."""
    t0, w = stage.t0, cfg.window
    mine = stage.rows[rows.member[stage.rows] == mem.index]
    r_all = _block_ratio(mem.seed, lx, lt, ex_x[mine], rows.t[mine], stage, cfg)
    fits = []
    for t in range(t0, stage.t1):
        near = np.abs(rows.t[mine] - t) <= w
        ridx = mine[near]
        train = ridx[is_train[ridx]]
        if len(train) == 0:
            mem.kept += 1
            continue
        n_l = int((np.abs(lt - t) <= w).sum())
        if r_all is not None and n_l >= cfg.min_learner:
            wt = weights(r_all[near], alpha=cfg.alpha, clip=cfg.clip, self_normalize=cfg.self_normalize)
            st = weight_stats(wt, r_all[near])
            mem.ess_frac.append(st.ess_fraction)
            mem.ess_abs.append(st.ess)
            mem.max_w.append(st.max_weight)
            history.append({"t": t, "seed": mem.seed, "weights/ess_fraction": st.ess_fraction,
                            "weights/max": st.max_weight, "charts/learner_states": n_l, "charts/expert_rows": len(ridx)})
        else:
            wt = np.ones(len(ridx))
            mem.uniform += 1
        wrow = np.zeros(len(stage.rows))
        wrow[stage.where[ridx]] = wt
        fits.append(_Fit((mem.index, t), wrow, stage.where[train], stage.where[ridx[is_val[ridx]]], mem.last,
                         mem.seed * 100_003 + t))
    return fits


def _block_ratio(seed: int, lx: np.ndarray, lt: np.ndarray, ex_x: np.ndarray, ex_t: np.ndarray, stage: _Stage,
                 cfg: ForwardConfig) -> np.ndarray | None:
    """One ratio per block, with the time step as a feature: r̂(s, t) ≈ d_π̂^t(s) / d_π*^t(s) on the
    member's expert rows of the window (None when there are too few learner states or expert rows)."""
    t0, w = stage.t0, cfg.window
    span = float(stage.t_end - (t0 - w))
    lsel = (lt >= t0 - w) & (lt < stage.t_end)
    # past the end of every demonstration (e.g. the expert reached the goal sooner than the
    # learner) there is nothing to reweigh: those steps keep the previous policy
    if not (lsel.sum() >= cfg.min_learner and len(ex_x) >= 2):
        return None
    lxt = np.concatenate([lx[lsel], ((lt[lsel] - t0) / span)[:, None]], axis=1)
    ext = np.concatenate([ex_x, ((ex_t - t0) / span)[:, None]], axis=1)
    _, r_all, _ = cov_weights(lxt, ext, replace(cfg, alpha=1.0, clip=None), seed=seed * 100_003 + t0)
    return r_all
