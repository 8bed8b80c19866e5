"""What ALICE-Cov returns per seed on the iterative schedule: each run's iterate by ``selection``,
the α by ``alpha_selection`` (with ``alpha_grid``), the coverage gate, and the refit on every
demonstration.

**Coverage gate** (``min_coverage``): when less than this fraction of the BC start's roll-out
states lie within the demonstrations' support (``alice_il.density.support.coverage``), the seed
returns the BC start — the Hard regime, where reweighting the expert's samples cannot supply
what they never cover. Its runs that would be refitted retire after the BC start (``cov.py``), so
they enter the row at iterate 0.

**Refit on everything** (``refit_all``, with ``warm_start = False``): the held-out trajectories
serve the choice of (α, iterate) only; the returned policy is then fitted again on all of the
seed's demonstrations with that iterate's weights (uniform for the BC start: the library's BC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from alice_il.algorithms.alice.iterative import Run
from alice_il.algorithms.alice.losses import Loss
from alice_il.algorithms.api import TrainInputs
from alice_il.algorithms.bc import Pool
from alice_il.algorithms.fit import FitConfig, fit_policies, learners
from alice_il.algorithms.iterates import select_iterate
from alice_il.density import WeightStats
from alice_il.policies import LearnerPolicy, PolicyConfig
from alice_il.types import Policy

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_cov import IterativeConfig


@dataclass
class Evidence:
    """What ALICE-Cov logs of one run (a seed, ``member``, with one candidate α): where the seed's
    expert rows sit in the pool and, per iterate, its held-out losses and weight statistics."""

    member: int
    alpha: float
    rows: np.ndarray  # the seed's rows of the pool
    val: np.ndarray  # the seed's validation rows of the pool
    val_u: list[float] = field(default_factory=list)
    val_w: list[float] = field(default_factory=list)
    val_c: list[float] = field(default_factory=list)  # with alpha_grid: the criterion (weights r̂**alpha_eval)
    stats: list[WeightStats] = field(default_factory=list)
    coverage: float = math.nan  # of the BC start's roll-out states by the seed's demonstrations
    retired: bool = False  # decided after the BC start (the coverage gate): no further iterates


#: selection setting -> (the run's per-iterate scores, the rule that picks from them)
_RULES = {"val-weighted": ("val_w", "lowest"), "val": ("val_u", "lowest"), "return": ("returns", "highest"),
          "last": ("returns", "last")}


def _selected(ev: Evidence, run: Run, selection: str) -> int:
    scores, rule = _RULES[selection]
    return select_iterate(run.returns if scores == "returns" else getattr(ev, scores), rule)


def results(evidence: list[Evidence], runs: list[Run], iterates: list[list[LearnerPolicy]], aggs: list[WeightStats],
            cfg: IterativeConfig) -> tuple[list[LearnerPolicy], list[dict[str, Any]], list[dict[str, Policy]],
                                           list[tuple[int, int]]]:
    """Per seed: each of its runs' iterate by ``selection``, then (with ``alpha_grid``) the run by
    ``alpha_selection`` — from that seed's own runs only, so a row never depends on other seeds.
    Returns the policies, row fields, other policies to evaluate and each seed's chosen (run, iterate)."""
    out: list[LearnerPolicy] = []
    infos: list[dict[str, Any]] = []
    also: list[dict[str, Policy]] = []
    picks: list[tuple[int, int]] = []
    K = len(cfg.alphas)
    for m in range(len(runs) // K):
        rs = list(range(m * K, (m + 1) * K))
        chosen = [_selected(evidence[r], runs[r], cfg.selection) for r in rs]
        k = 0 if cfg.alpha_grid is None else _pick_alpha([runs[r] for r in rs], [evidence[r] for r in rs], chosen,
                                                          cfg.alpha_selection)
        cov_ = evidence[rs[0]].coverage  # computed on the seed's first candidate (all share the BC start)
        uncovered = cov_ < cfg.min_coverage  # NaN (no held-out rows) is never below
        if uncovered:  # the coverage gate: the BC start (iterate 0 of the first candidate, α = 0 with a grid)
            k, chosen[0] = 0, 0
        r, c = rs[k], chosen[k]
        picks.append((r, c))
        info = _info(evidence[r], runs[r], c, cfg.selection, aggs[r]) | {
            "coverage": float(cov_), "coverage_gate": bool(uncovered), "refit_all": cfg.refit_all}
        if cfg.alpha_grid is not None:
            info |= _grid_info([runs[j] for j in rs], [evidence[j] for j in rs], chosen, k, cfg)
            also.append({f"alpha_{evidence[j].alpha:g}": iterates[chosen[i]][j] for i, j in enumerate(rs)})
        else:
            also.append({})
        p = iterates[c][r]
        p.info.update({"algo": "alice-cov", **info})
        out.append(p)
        infos.append(info)
    return out, infos, also, picks


def _pick_alpha(runs: list[Run], evidence: list[Evidence], chosen: list[int], rule: str) -> int:
    """The candidate a seed returns: the lowest criterion at each candidate's returned iterate
    (NaN counts as worst; ties go to the smaller α), or with ``rule="return"`` the highest roll-out return."""
    if rule == "return":
        return select_iterate([run.returns[c] for run, c in zip(runs, chosen)], "highest")
    return select_iterate([ev.val_c[c] for ev, c in zip(evidence, chosen)], "lowest")


def _grid_info(runs: list[Run], evidence: list[Evidence], chosen: list[int], k: int,
               cfg: IterativeConfig) -> dict[str, Any]:
    """The α-selection fields of a seed's row: every candidate's criterion, roll-out return (of its
    returned iterate: the training roll-outs) and iterate, and whether the chosen α is the best by
    that return (ties count as best)."""
    rets = [float(run.returns[c]) for run, c in zip(runs, chosen)]
    best = select_iterate(rets, "highest")
    return {
        "alpha": float(evidence[k].alpha),
        "alpha_selection": cfg.alpha_selection,
        "alpha_eval": float(cfg.alpha_eval),
        "alpha_candidates": [float(ev.alpha) for ev in evidence],
        "alpha_criteria": [float(ev.val_c[c]) for ev, c in zip(evidence, chosen)],
        "alpha_returns": rets,
        "alpha_iterates": [int(c) for c in chosen],
        "alpha_selected": float(evidence[k].alpha),
        "alpha_best_return": float(evidence[best].alpha),
        "alpha_selected_is_best_return": bool(rets[k] >= rets[best]),
        "env_steps": int(sum(run.env_steps for run in runs)),  # every candidate's roll-outs
    }


def _info(ev: Evidence, run: Run, c: int, selection: str, agg: WeightStats) -> dict[str, Any]:
    """The row fields of a run whose iterate ``c`` was selected (``agg``: statistics of the last
    aggregated weights on its training rows)."""
    best = select_iterate(run.returns, "highest")
    return {
        "expert_queries": 0,
        "variant": "iterative",
        "selection": selection,
        "selected_iterate": c,
        "best_return_iterate": best,
        # ties count as best: the chosen iterate's roll-out return equals the best one
        "selected_is_best_return": bool(run.returns[c] >= run.returns[best]),
        "iterate_returns": [float(x) for x in run.returns],
        "iterate_val": [float(x) for x in ev.val_u],
        "iterate_val_weighted": [float(x) for x in ev.val_w],
        "iterate_ess_fraction": [float(st.ess_fraction) for st in ev.stats],
        "iterate_max_weight": [float(st.max_weight) for st in ev.stats],
        "ess": float(agg.ess),
        "ess_fraction": float(agg.ess_fraction),
        "max_weight": float(agg.max_weight),
        "env_steps": int(run.env_steps),
    }


def refit_all(picks: list[tuple[int, int]], W_hist: list[np.ndarray], pool: Pool, task: TrainInputs,
              pcfg: PolicyConfig, cfg: IterativeConfig, refit_cfg: FitConfig, loss: Loss,
              chosen: list[LearnerPolicy]) -> list[LearnerPolicy]:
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
        fit = fit_policies(pool.X, pool.Y, rows, [np.zeros(0, dtype=np.int64)] * len(idx), [task.seeds[m] for m in idx],
                           pcfg, task.space, refit_cfg if weighted else cfg.bc.fit, weights=W,
                           loss=loss if weighted else None, progress=task.progress,
                           desc="alice-cov: refit on all demonstrations")
        for m, p in zip(idx, learners(fit)):
            p.info.update({**chosen[m].info, "refit_all": True})
            out[m] = p
    return out
