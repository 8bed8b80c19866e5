"""ALICE-Cov, iterative (stationary): the paper's Algorithm 1 with Loss 1.

    π̂⁰ ← BC on the demonstrations
    for i = 0, 1, …, N:
        roll out π̂ⁱ in the simulator (no expert: labels are never looked at)
        fit r̂ᵢ ≈ d_π̂ⁱ / d_π* between the visited states and the expert's states
        wᵢ ← r̂ᵢ(s*)**α, clipped, self-normalised, on every expert row (ESS logged)
        score π̂ⁱ for selection (held-out expert rows, weighted by its own wᵢ; its roll-out return)
        if i == N: stop
        aggregate: W ← mean(w₀ … wᵢ)   — the average of all iterations' weighted losses
                                          Σⱼ mean_rows(wⱼ ℓ) / (i+1) = mean_rows(W ℓ)
        π̂ⁱ⁺¹ ← fit cov(base) with weights W, warm-started from π̂ⁱ (or afresh: ``warm_start``)
    return the iterate chosen by ``selection``

Every seed is one member of a seed-batched fit (``fit_policies``); roll-outs and ratio fits are
per seed. Selection rules (explicit, no hidden default behaviour):

* ``"val-weighted"`` (default, no reward access): lowest base loss on the member's held-out
  expert trajectories weighted by the iterate's own ratio weights — an importance-sampling
  estimate of the iterate's loss on its own state distribution.
* ``"val"``: lowest unweighted held-out loss (the BC criterion).
* ``"return"``: highest mean return of the iterate's roll-outs (needs reward access).
* ``"last"``: the final iterate.

Whatever the rule, the returns of every iterate's roll-outs are reported, so one can count how
often the rule picked the best iterate by return.

**α by validation** (``alpha_grid``, e.g. ``(0, 0.25, 0.5, 1)``; the paper tunes α on
validation, and α = 0 is BC's weighting, so the choice can fall back to it): the loop above runs
once per candidate α and seed — every (seed, α) pair is one member of the batched fits, all
candidates of a seed start from the same BC fit and use the same roll-out and ratio seeds, so a
candidate is bit for bit the run with that ``alpha`` alone — and each seed returns the candidate
whose returned iterate has the lowest **criterion**: the base loss on the seed's held-out expert
trajectories weighted by r̂^``alpha_eval`` of *that iterate's own* roll-out states (the ratio its
iterate was scored with), with the same clipping and self-normalisation for every candidate.
The weighting is fixed (α_eval = 1 by default) and is not each candidate's training α: the
criterion must estimate one quantity — the loss on the candidate's own state distribution — for
all candidates; with each candidate's own α, α = 0 would be scored by the unweighted (off-policy)
loss, which is systematically the smallest, and would win by construction. Nothing in training
or in this choice uses an expert query or the reward (``alpha_selection="return"`` is a labelled
diagnostic with reward access). The choice is per seed, so a row never depends on other seeds.

**Refit on everything** (``refit_all``, with ``warm_start = False``): the held-out trajectories
serve the choice of (α, iterate) only; the returned policy is then fitted again on all of the
seed's demonstrations with that iterate's weights (uniform for the BC start: the library's BC).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from alice_il import seeds as streams
from alice_il.algorithms.alice.losses import Loss, base, cov
from alice_il.algorithms.alice.ratio import CovConfig, cov_weights, expert_rows, ratio_inputs, trajectory_rows
from alice_il.algorithms.bc import BCConfig, Pool, held_out_bc
from alice_il.algorithms.fit import FitConfig, fit_policies
from alice_il.algorithms.iterates import run_iterates, select_iterate
from alice_il.data import rollout
from alice_il.density import WeightStats, weight_stats, weights
from alice_il.density.support import coverage
from alice_il.envs import Space
from alice_il.policies import LearnerPolicy, PolicyConfig, imitation_loss
from alice_il.types import Policy, Trajectory

SELECTIONS = ("val-weighted", "val", "return", "last")
ALPHA_SELECTIONS = ("val-weighted", "return")


@dataclass(frozen=True)
class IterativeConfig(CovConfig):
    """ALICE-Cov iterative settings (plus the shared ``CovConfig`` ratio settings)."""

    iterations: int = 4
    """N: weighted refits after the BC start (iterates 0..N are scored)."""
    episodes: int = 10
    """Learner roll-out episodes per iteration and seed (the sample of d_π̂ⁱ)."""
    iter_steps: int | None = None
    """Gradient steps of each refit (None: the BC budget ``bc.fit.steps``)."""
    warm_start: bool = True
    """Refit from the previous iterate (True) or from the BC start's initialisation (False: each
    refit is a fresh fit of the aggregated weighted loss, so with uniform weights — α = 0, or a
    ratio that is flat on the expert rows — every iterate is the BC start bit for bit)."""
    time_feature: bool = False
    """Append t / T to the ratio input (a time-aware ratio for a stationary policy)."""
    selection: str = "val-weighted"
    """Which iterate to return: val-weighted | val | return | last (see module docstring)."""
    min_coverage: float = 0.0
    """Coverage gate (0: off): when less than this fraction of the BC start's roll-out states lie
    within the demonstrations' support (``alice_il.density.support.coverage`` of the ratio inputs,
    the support radius set by the seed's held-out expert rows), the seed returns the BC start —
    the Hard regime, where reweighting the expert's samples cannot supply what they never cover."""
    alpha_grid: tuple[float, ...] | None = None
    """Candidate α values, increasing, the first 0 (BC's weights): one run per candidate and seed,
    each seed returns the candidate chosen by ``alpha_selection``. None: the single ``alpha``."""
    alpha_eval: float = 1.0
    """With ``alpha_grid``: the criterion weighs held-out rows by r̂**alpha_eval of each candidate's
    own roll-outs (the same weighting, clip and self-normalisation for every candidate)."""
    alpha_selection: str = "val-weighted"
    """With ``alpha_grid``: "val-weighted" (no reward: the lowest criterion) or "return" (a
    diagnostic with reward access: the highest roll-out return of the candidate's iterate)."""
    refit_all: bool = False
    """After the selection, fit the chosen iterate's weighted loss again on *all* the seed's
    demonstrations, the held-out ones included (select on validation, then train on everything):
    the BC start — chosen, or returned by the coverage gate — becomes the library's BC bit for bit,
    an iterate i ≥ 1 a fresh fit of its aggregated weights on every row. Needs ``warm_start = False``."""
    bc: BCConfig = field(default_factory=held_out_bc)
    """Learner settings; 20% of the demonstration trajectories held out for the selection rules."""
    """The learner class, the optimisation settings and the validation split (set by the caller)."""

    def check(self) -> None:
        from alice_il.types import check_choice, check_range

        super().check()
        check_choice("selection", self.selection, SELECTIONS)
        check_range("iterations", self.iterations, 0, 1000, integer=True)
        check_range("episodes", self.episodes, 1, 100_000, integer=True)
        if self.iter_steps is not None:
            check_range("iter_steps", self.iter_steps, 1, 100_000_000, integer=True)
        check_range("alpha_eval", self.alpha_eval, 0, None)
        check_range("min_coverage", self.min_coverage, 0, 1)
        if self.min_coverage > 0 and self.bc.val_fraction <= 0:
            raise ValueError(f"min_coverage = {self.min_coverage} sets the support radius from held-out demonstrations, "
                             "but val_fraction is 0: set val_fraction > 0 (e.g. 0.2) or min_coverage = 0")
        check_choice("alpha_selection", self.alpha_selection, ALPHA_SELECTIONS)
        if self.refit_all and self.warm_start:
            raise ValueError("refit_all fits the chosen iterate's weighted loss again from scratch on all demonstrations; "
                             "it needs warm_start = false (or set refit_all = false)")
        if self.bc.val_fraction <= 0 and (self.selection.startswith("val") or
                                          (self.alpha_grid is not None and self.alpha_selection == "val-weighted")):
            raise ValueError(f"selection {self.selection!r} (and alpha_selection with alpha_grid) picks by a held-out loss "
                             "on demonstrations, but val_fraction is 0: set val_fraction > 0 (e.g. 0.2, ALICE-Cov's "
                             "default) or selection='last'")
        g = self.alpha_grid
        if g is not None:
            if len(g) < 2 or g[0] != 0 or any(not (math.isfinite(a) and b > a) for a, b in zip(g, g[1:])):
                raise ValueError(f"alpha_grid must be at least 2 increasing values starting at 0 (α = 0: BC's weights, "
                                 f"the fallback), e.g. [0.0, 0.25, 0.5, 1.0]; got {list(g)}")
            if not math.isfinite(g[-1]):
                raise ValueError(f"alpha_grid values must be finite; got {list(g)}")
            if self.alpha != 1.0:
                raise ValueError(f"alpha = {self.alpha} and alpha_grid exclude each other: leave alpha at its default "
                                 "(the grid's candidates replace it)")

    @property
    def alphas(self) -> tuple[float, ...]:
        """The candidate α values: ``alpha_grid``, or the single ``alpha``."""
        return self.alpha_grid if self.alpha_grid is not None else (self.alpha,)


@dataclass
class CovResult:
    policies: list[Any]  # per seed: the selected policy
    info: list[dict[str, Any]]  # per seed: extra results-row fields
    history: list[dict[str, Any]] = field(default_factory=list)  # one row per (iterate, seed)
    also_evaluate: list[dict[str, Policy]] = field(default_factory=list)  # per seed (or empty): other policies to evaluate


def rollout_seed(seed: int, iteration: int) -> int:
    """Reset seeds of training roll-outs: disjoint from demonstration and evaluation seeds."""
    return streams.reset_seed(seed, "cov-rollout", iteration)


def row_outputs(policy: LearnerPolicy, X: np.ndarray) -> torch.Tensor:
    """``policy``'s network outputs on feature rows ``X`` (n, F; the pool's, before standardisation)."""
    x = torch.from_numpy(((X - policy.mean) / policy.std).astype(np.float32))[None]
    with torch.no_grad():
        return policy.model(x)[0]


def row_losses(policy: LearnerPolicy, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Base imitation loss of ``policy`` on feature rows ``X`` (n, F) with labels ``Y``."""
    if len(X) == 0:
        return np.zeros(0)
    with torch.no_grad():
        out = row_outputs(policy, X)
        return imitation_loss(out, torch.from_numpy(np.asarray(Y)), policy.cfg, policy.space).double().numpy()


@dataclass
class _Member:
    """One run of ALICE-Cov iterative — a seed (``index``: its place among the seeds) with one
    candidate α: where the seed's expert rows sit in the pool and, per iterate, what its roll-out
    and ratio fit gave (returns, held-out losses, weight statistics)."""

    seed: int
    index: int
    alpha: float
    rows: np.ndarray  # its rows of the pool
    val: np.ndarray  # its validation rows of the pool
    returns: list[float] = field(default_factory=list)
    val_u: list[float] = field(default_factory=list)
    val_w: list[float] = field(default_factory=list)
    val_c: list[float] = field(default_factory=list)  # with alpha_grid: the criterion (weights r̂**alpha_eval)
    stats: list[WeightStats] = field(default_factory=list)
    env_steps: int = 0
    coverage: float = math.nan  # of the BC start's roll-out states by the member's demonstrations


def train_alice_cov_iterative(
    demo_sets: Sequence[list[Trajectory]],
    env_id: str,
    space: Space,
    cfg: IterativeConfig,
    seeds: Sequence[int],
    *,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
) -> CovResult:
    """Train one ALICE-Cov (iterative) policy per seed from ``demo_sets[i]`` (with simulator
    states) and the simulator ``env_id``; never queries an expert. With ``alpha_grid`` every seed
    runs once per candidate α and returns the one its query-free criterion picks."""
    cfg.check()
    seeds = [int(s) for s in seeds]
    pcfg = cfg.bc.policy.resolved(space)
    rows = expert_rows(demo_sets, seeds, pcfg, space, cfg.bc.val_fraction)
    pool = rows.pool
    th = rows.horizon if cfg.time_feature else None
    ex_x = ratio_inputs(rows.obs, rows.states, rows.t, cfg, pcfg, space, time_horizon=th)
    # one run per (seed, candidate α), seed-major; without alpha_grid, one per seed
    members = [_Member(s, m, a, np.flatnonzero(rows.member == m), pool.val_idx[m])
               for m, s in enumerate(seeds) for a in cfg.alphas]
    loss = cov(base(pcfg, space))
    t0 = time.perf_counter()
    start = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, seeds, pcfg, space, cfg.bc.fit,
                         progress=progress, desc="alice-cov: bc start")
    refit_cfg = replace(cfg.bc.fit, steps=cfg.iter_steps if cfg.iter_steps is not None else cfg.bc.fit.steps)
    W_hist: list[np.ndarray] = []  # each refitted iterate's ratio weights on every pool row, (runs, N)
    history: list[dict[str, Any]] = []
    bar = tqdm(total=cfg.iterations + 1, desc="alice-cov iterative", disable=None if progress else True, leave=False)

    def score(i: int, policies: list[LearnerPolicy]) -> None:
        W_i = np.zeros((len(members), len(pool.X)))
        for r, (mem, policy) in enumerate(zip(members, policies)):
            trajs = rollout(env_id, policy, cfg.episodes, seed=rollout_seed(mem.seed, i), env_kwargs=env_kwargs,
                            record_states=cfg.ratio_on == "state")
            lo, ls, lt = trajectory_rows(trajs)
            lx = ratio_inputs(lo, ls, lt, cfg, pcfg, space, time_horizon=th)
            W_i[r, mem.rows], ratio, st = cov_weights(lx, ex_x[mem.rows], replace(cfg, alpha=mem.alpha),
                                                      seed=streams.reset_seed(mem.seed, "cov-ratio", i))
            _record(mem, trajs, st, policy, pool, W_i[r], _criterion_weights(ratio, mem, cfg))
            if i == 0 and mem.alpha == cfg.alphas[0] and len(mem.val):  # a seed's candidates share the BC start
                mem.coverage = coverage(lx, ex_x[pool.train_idx[mem.index]], ex_x[mem.val])
            history.append(_history_row(i, mem, st, len(lx), time.perf_counter() - t0, cfg.alpha_grid is not None))
        if i < cfg.iterations:
            W_hist.append(W_i)
        bar.update(1)

    def refit(i: int, policies: list[LearnerPolicy]) -> list[LearnerPolicy]:
        # the aggregate of all iterations' weighted losses: Σⱼ mean_rows(wⱼ ℓ) / (i+1) = mean_rows(W ℓ)
        W = np.mean(W_hist, axis=0)
        return fit_policies(pool.X, pool.Y, [pool.train_idx[mem.index] for mem in members],
                            [pool.val_idx[mem.index] for mem in members], [mem.seed for mem in members], pcfg, space,
                            refit_cfg, weights=W, init=policies if cfg.warm_start else None, loss=loss, progress=progress,
                            desc=f"alice-cov: refit {i + 1}").policies

    iterates = run_iterates([start.policies[mem.index] for mem in members], cfg.iterations, score, refit)
    bar.close()
    W_last = np.mean(W_hist, axis=0) if W_hist else np.ones((len(members), len(pool.X)))
    aggs = [weight_stats(W_last[r, pool.train_idx[mem.index]]) for r, mem in enumerate(members)]
    res, picks = _results(members, iterates, aggs, cfg, history)
    if cfg.refit_all:
        res.policies = _refit_all(picks, W_hist, pool, seeds, pcfg, space, cfg, refit_cfg, loss, res.policies, progress)
    return res


def _refit_all(picks: list[tuple[int, int]], W_hist: list[np.ndarray], pool: Pool, seeds: list[int], pcfg: PolicyConfig,
               space: Space, cfg: IterativeConfig, refit_cfg: FitConfig, loss: Loss, chosen: list[LearnerPolicy],
               progress: bool) -> list[LearnerPolicy]:
    """Each seed's chosen (run, iterate) in ``picks`` fitted again on all the seed's rows: the BC
    start as BC is fitted (no weights, the BC settings: the library's BC bit for bit), an iterate
    i ≥ 1 as it was refitted (its aggregated weights mean(W₀ … W_{i−1}), the refit settings) —
    one batched fit per kind, so a seed's policy never depends on the other seeds'."""
    out = list(chosen)
    for weighted in (False, True):
        idx = [m for m, (_, c) in enumerate(picks) if (c > 0) == weighted]
        if not idx:
            continue
        rows = [np.sort(np.concatenate([pool.train_idx[m], pool.val_idx[m]])) for m in idx]
        W = np.stack([np.mean(W_hist[:picks[m][1]], axis=0)[picks[m][0]] for m in idx]) if weighted else None
        fit = fit_policies(pool.X, pool.Y, rows, [np.zeros(0, dtype=np.int64)] * len(idx), [seeds[m] for m in idx], pcfg,
                           space, refit_cfg if weighted else cfg.bc.fit, weights=W, loss=loss if weighted else None,
                           progress=progress, desc="alice-cov: refit on all demonstrations")
        for m, p in zip(idx, fit.policies):
            p.info.update({**chosen[m].info, "refit_all": True})
            out[m] = p
    return out


def _criterion_weights(ratio: np.ndarray, mem: _Member, cfg: IterativeConfig) -> np.ndarray | None:
    """With ``alpha_grid``: the criterion's weights on the member's rows, r̂**alpha_eval of the
    iterate's own ratio with the run's clip and self-normalisation (the same for every candidate)."""
    if cfg.alpha_grid is None:
        return None
    return weights(ratio, alpha=cfg.alpha_eval, clip=cfg.clip, self_normalize=cfg.self_normalize)


def _history_row(i: int, mem: _Member, st: WeightStats, n_learner: int, time_s: float, grid: bool) -> dict[str, Any]:
    row = {"iteration": i, "seed": mem.seed, "charts/rollout_return": mem.returns[-1], "losses/val": mem.val_u[-1],
           "losses/val_weighted": mem.val_w[-1], "weights/ess": st.ess, "weights/ess_fraction": st.ess_fraction,
           "weights/max": st.max_weight, "ratio/mean_on_expert": st.mean_ratio, "charts/learner_states": n_learner,
           "time_s": time_s}
    if grid:
        row |= {"alpha": mem.alpha, "losses/val_criterion": mem.val_c[-1]}
    return row


def _record(mem: _Member, trajs: list[Trajectory], st: WeightStats, policy: LearnerPolicy, pool: Pool,
            w: np.ndarray, w_crit: np.ndarray | None) -> None:
    """Add an iterate's evidence to its member: roll-out return, held-out loss unweighted and
    weighted by the iterate's own ratio weights ``w`` (on every pool row), weight statistics, and
    with ``w_crit`` (on the member's rows) the α-selection criterion."""
    mem.returns.append(float(np.mean([tr.ret for tr in trajs])))
    mem.env_steps += sum(len(tr) for tr in trajs)
    v = mem.val
    lv = row_losses(policy, pool.X[v], pool.Y[v])
    mem.val_u.append(float(lv.mean()) if len(v) else np.nan)
    mem.val_w.append(float((lv * w[v]).sum() / w[v].sum()) if len(v) else np.nan)
    if w_crit is not None:
        wc = np.zeros(len(pool.X))
        wc[mem.rows] = w_crit
        mem.val_c.append(float((lv * wc[v]).sum() / wc[v].sum()) if len(v) else np.nan)
    mem.stats.append(st)


#: selection setting -> (the member's per-iterate scores, the rule that picks from them)
_RULES = {"val-weighted": ("val_w", "lowest"), "val": ("val_u", "lowest"), "return": ("returns", "highest"),
          "last": ("returns", "last")}


def _selected(mem: _Member, selection: str) -> int:
    scores, rule = _RULES[selection]
    return select_iterate(getattr(mem, scores), rule)


def _results(members: list[_Member], iterates: list[list[LearnerPolicy]], aggs: list[WeightStats],
             cfg: IterativeConfig, history: list[dict[str, Any]]) -> tuple[CovResult, list[tuple[int, int]]]:
    """Per seed: each of its runs' iterate by ``selection``, then (with ``alpha_grid``) the run by
    ``alpha_selection`` — from that seed's own runs only, so a row never depends on other seeds.
    Also returns each seed's chosen (run, iterate)."""
    out_pols: list[Any] = []
    infos: list[dict[str, Any]] = []
    also: list[dict[str, Policy]] = []
    picks: list[tuple[int, int]] = []
    K = len(cfg.alphas)
    for m in range(len(members) // K):
        runs = list(range(m * K, (m + 1) * K))
        chosen = [_selected(members[r], cfg.selection) for r in runs]
        k = 0 if cfg.alpha_grid is None else _pick_alpha([members[r] for r in runs], chosen, cfg.alpha_selection)
        cov_ = members[runs[0]].coverage  # computed on the seed's first candidate (all share the BC start)
        uncovered = cov_ < cfg.min_coverage  # NaN (no held-out rows) is never below
        if uncovered:  # the coverage gate: the BC start (iterate 0 of the first candidate, α = 0 with a grid)
            k, chosen[0] = 0, 0
        r, c = runs[k], chosen[k]
        picks.append((r, c))
        info = _info(members[r], c, cfg.selection, aggs[r]) | {"coverage": float(cov_), "coverage_gate": bool(uncovered),
                                                               "refit_all": cfg.refit_all}
        if cfg.alpha_grid is not None:
            info |= _grid_info([members[j] for j in runs], chosen, k, cfg)
            also.append({f"alpha_{members[j].alpha:g}": iterates[chosen[i]][j] for i, j in enumerate(runs)})
        p = iterates[c][r]
        p.info.update({"algo": "alice-cov", **info})
        out_pols.append(p)
        infos.append(info)
    return CovResult(out_pols, infos, history, also), picks


def _pick_alpha(runs: list[_Member], chosen: list[int], rule: str) -> int:
    """The candidate a seed returns: the lowest criterion at each candidate's returned iterate
    (NaN counts as worst; ties go to the smaller α), or with ``rule="return"`` the highest roll-out return."""
    if rule == "return":
        return select_iterate([run.returns[c] for run, c in zip(runs, chosen)], "highest")
    return select_iterate([run.val_c[c] for run, c in zip(runs, chosen)], "lowest")


def _grid_info(runs: list[_Member], chosen: list[int], k: int, cfg: IterativeConfig) -> dict[str, Any]:
    """The α-selection fields of a seed's row: every candidate's criterion, roll-out return (of its
    returned iterate: the training roll-outs, 10 episodes by default) and iterate, and whether the
    chosen α is the best by that return (ties count as best)."""
    rets = [float(run.returns[c]) for run, c in zip(runs, chosen)]
    best = select_iterate(rets, "highest")
    return {
        "alpha": float(runs[k].alpha),
        "alpha_selection": cfg.alpha_selection,
        "alpha_eval": float(cfg.alpha_eval),
        "alpha_candidates": [float(run.alpha) for run in runs],
        "alpha_criteria": [float(run.val_c[c]) for run, c in zip(runs, chosen)],
        "alpha_returns": rets,
        "alpha_iterates": [int(c) for c in chosen],
        "alpha_selected": float(runs[k].alpha),
        "alpha_best_return": float(runs[best].alpha),
        "alpha_selected_is_best_return": bool(rets[k] >= rets[best]),
        "env_steps": int(sum(run.env_steps for run in runs)),  # every candidate's roll-outs
    }


def _info(mem: _Member, c: int, selection: str, agg: WeightStats) -> dict[str, Any]:
    """The results-row fields of a member whose iterate ``c`` was selected (``agg``: statistics of
    the last aggregated weights on its training rows)."""
    best = select_iterate(mem.returns, "highest")
    return {
        "expert_queries": 0,
        "variant": "iterative",
        "selection": selection,
        "selected_iterate": c,
        "best_return_iterate": best,
        # ties count as best: the chosen iterate's roll-out return equals the best one
        "selected_is_best_return": bool(mem.returns[c] >= mem.returns[best]),
        "iterate_returns": [float(x) for x in mem.returns],
        "iterate_val": [float(x) for x in mem.val_u],
        "iterate_val_weighted": [float(x) for x in mem.val_w],
        "iterate_ess_fraction": [float(st.ess_fraction) for st in mem.stats],
        "iterate_max_weight": [float(st.max_weight) for st in mem.stats],
        "ess": float(agg.ess),
        "ess_fraction": float(agg.ess_fraction),
        "max_weight": float(agg.max_weight),
        "env_steps": int(mem.env_steps),
    }
