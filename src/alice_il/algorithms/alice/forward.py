"""ALICE-Cov, forward training (non-stationary): one policy π_t per time step.

    π_{-1} ← BC on all demonstrations
    for t = 0 … T−1:
        roll in π_0 … π_{t−1} in the simulator to sample the learner's states at t
        r̂_t ≈ d_π̂^t / d_π*^t, fitted between learner states at t and expert states at t
        π_t ← fit cov(base) on the expert rows at t, weights r̂_t(s*)**α, warm start π_{t−1}

**Window** ``w``: both samples of step t pool the steps t−w … t+w (expert rows and learner
roll-in states alike), because a single step holds only one row per trajectory.

**Blocks** ``B`` (batching across t): the steps t0 … t0+B−1 of a block are fitted together as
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

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
from tqdm.auto import tqdm

from alice_il import seeds as streams
from alice_il.algorithms.alice.iterative import CovResult
from alice_il.algorithms.alice.losses import base, cov
from alice_il.algorithms.alice.ratio import CovConfig, ExpertRows, cov_weights, expert_rows, ratio_inputs
from alice_il.algorithms.bc import BCConfig, Pool, held_out_bc
from alice_il.algorithms.fit import fit_policies
from alice_il.data import rollout
from alice_il.density import weight_stats, weights
from alice_il.envs import Space
from alice_il.policies import LearnerPolicy
from alice_il.policies.nonstationary import TimeIndexedPolicy
from alice_il.types import Policy, Trajectory


@dataclass(frozen=True)
class ForwardConfig(CovConfig):
    """ALICE-Cov forward settings (plus the shared ``CovConfig`` ratio settings)."""

    episodes: int = 20
    """Learner roll-in episodes per seed (the sample of d_π̂^t)."""
    window: int = 5
    """Steps t−w … t+w feed the fit and the ratio of step t."""
    block: int = 10
    """Steps fitted together per stage (1 = exact forward training)."""
    steps_per_t: int = 100
    """Gradient steps of each warm-started per-step fit (few: the warm start is the prior)."""
    eval_every: int = 100
    """Validation / checkpoint interval of the per-step fits."""
    horizon: int | None = None
    """T: number of per-step policies (None: the longest demonstration)."""
    min_learner: int = 10
    """Fewer learner states than this in a step's window: uniform weights at that step."""
    bc: BCConfig = field(default_factory=held_out_bc)
    """The learner class, the optimisation settings (of the BC start) and the validation split."""

    def check(self) -> None:
        from alice_il.types import check_range

        super().check()
        check_range("episodes", self.episodes, 1, 100_000, integer=True)
        check_range("window", self.window, 0, 100_000, integer=True)
        check_range("block", self.block, 1, 100_000, integer=True)
        check_range("steps_per_t", self.steps_per_t, 1, 100_000_000, integer=True)
        check_range("eval_every", self.eval_every, 1, None, integer=True)
        check_range("min_learner", self.min_learner, 0, None, integer=True)
        if self.horizon is not None:
            check_range("horizon", self.horizon, 1, 1_000_000, integer=True)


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
class _Member:
    """One seed of forward ALICE-Cov: its BC start, the per-step policies fitted so far, its roll-in
    checkpoints and the logged evidence (ESS and max weight per reweighted step, counts)."""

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


def train_alice_cov_forward(
    demo_sets: Sequence[list[Trajectory]],
    env_id: str,
    space: Space,
    cfg: ForwardConfig,
    seeds: Sequence[int],
    *,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
) -> CovResult:
    """Train one time-indexed ALICE-Cov (forward) policy per seed; never queries an expert."""
    cfg.check()
    seeds = [int(s) for s in seeds]
    pcfg = cfg.bc.policy.resolved(space)
    rows = expert_rows(demo_sets, seeds, pcfg, space, cfg.bc.val_fraction)
    pool = rows.pool
    ex_x = ratio_inputs(rows.obs, rows.states, rows.t, cfg, pcfg, space)
    is_train, is_val = _masks(pool)
    H, B, w = cfg.horizon or rows.horizon, cfg.block, cfg.window
    loss = cov(base(pcfg, space))
    fcfg = replace(cfg.bc.fit, steps=cfg.steps_per_t, eval_every=min(cfg.eval_every, cfg.steps_per_t))
    t_start = time.perf_counter()
    bc = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, seeds, pcfg, space, cfg.bc.fit,
                      progress=progress, desc="alice-cov: bc start")
    members = [_Member(m, s, p) for m, (s, p) in enumerate(zip(seeds, bc.policies))]
    history: list[dict[str, Any]] = []
    t_ck = 0
    bar = tqdm(total=H, desc="alice-cov forward", disable=None if progress else True, leave=False)
    for t0 in range(0, H, B):
        t1 = min(t0 + B, H)
        window = np.flatnonzero((rows.t >= t0 - w) & (rows.t < t1 + w))
        where = np.full(len(pool.X), -1, dtype=np.int64)
        where[window] = np.arange(len(window))
        stage = _Stage(t0, t1, min(t1 + w, H), window, where)
        fits: list[_Fit] = []
        for mem in members:
            lo, ls, lt = _stage_rollin(mem, env_id, cfg, stage, t_ck, pcfg.history, env_kwargs)
            lx = ratio_inputs(lo, ls, lt, cfg, pcfg, space) if len(lt) else np.zeros((0, ex_x.shape[1]))
            fits += _member_fits(mem, stage, lx, lt, ex_x, rows, is_train, is_val, cfg, history)
        fitted: dict[tuple[int, int], LearnerPolicy] = {}
        if fits:
            res = fit_policies(pool.X[window], pool.Y[window], [f.train for f in fits], [f.val for f in fits],
                               [f.seed for f in fits], pcfg, space, fcfg, weights=np.stack([f.weights for f in fits]),
                               init=[f.init for f in fits], loss=loss, progress=False)
            fitted = dict(zip([f.key for f in fits], res.policies))
        for mem in members:
            for t in range(t0, t1):
                mem.pis.append(fitted.get((mem.index, t), mem.last))
        t_ck = t0
        bar.update(t1 - t0)
        bar.set_postfix(alive=int(np.mean([m.alive_at[-1] for m in members])), s=f"{time.perf_counter() - t_start:.0f}")
    bar.close()
    infos = [mem.info(H) for mem in members]
    out = [TimeIndexedPolicy.from_policies(mem.pis, info={"algo": "alice-cov", **info}) for mem, info in zip(members, infos)]
    return CovResult(out, infos, history)


def _masks(pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """Per pool row: is it a training row, is it a validation row."""
    is_train = np.zeros(len(pool.X), dtype=bool)
    is_train[np.concatenate(pool.train_idx)] = True
    is_val = np.zeros(len(pool.X), dtype=bool)
    if any(len(v) for v in pool.val_idx):
        is_val[np.concatenate(pool.val_idx)] = True
    return is_train, is_val


def _stage_rollin(mem: _Member, env_id: str, cfg: ForwardConfig, stage: _Stage, t_ck: int, history: int,
                  env_kwargs: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll the member's π_0 … π_{t0−1} (the BC start for later steps) from its checkpoints at
    ``t_ck`` to the stage's end; keeps the new checkpoints at t0; returns the visited (obs, states, t)."""
    pol: Policy = TimeIndexedPolicy.from_policies(mem.pis) if mem.pis else mem.bc
    lo, ls, lt, mem.checkpoints, n_steps = _rollin(env_id, pol, rollin_seed(mem.seed), cfg.episodes, mem.checkpoints,
                                                   t_ck, stage.t_end, stage.t0, history, env_kwargs)
    mem.env_steps += n_steps
    mem.alive_at.append(len(mem.checkpoints))
    return lo, ls, lt


def _member_fits(mem: _Member, stage: _Stage, lx: np.ndarray, lt: np.ndarray, ex_x: np.ndarray, rows: ExpertRows,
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
