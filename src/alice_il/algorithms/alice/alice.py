"""**ALICE**, the recommended default: a composition of two candidates, a criterion and the
coverage gate, with zero expert queries and the same configuration for every task.

* **Candidates.** ALICE-Cov iterative (the paper's Algorithm 1) with α chosen per seed by
  validation from {0, 0.5, 1} (the paper's prescription: α = 0, BC's weights, is the fallback),
  refits from scratch (``warm_start = False``: with uniform weights every iterate is the BC start,
  so α = 0 is BC, and its refits reuse the BC start instead of fitting it again); and ALICE-Cov forward (one policy per time step, α = 1, its library defaults
  or ``forward_options``). Both are fitted on the 80% of the trajectories not held out.
* **Criterion.** Each seed's α choice and its forward policy are scored from their own roll-outs
  (``_Scorer``); the forward policy wins a seed when its roll-outs' (state, t / T) rows are more
  often inside the demonstrations' support (``coverage_t``).
* **Coverage gate** (``min_coverage = 0.5``): when the demonstrations do not cover the BC start's
  own states — the Hard regime, where reweighting cannot help and the held-out criterion is
  blind — the seed returns the BC start and, from the BC start's roll-outs on, trains nothing
  else: no refit of its α candidates (``CovLoss.retire``) and no forward candidate.
* **Refit on everything** (``refit_all = True``): the chosen candidate is fitted again on all the
  seed's demonstrations (α = 0 or the gate: exactly the library's BC).

The measurements behind these settings: the studies alice-calibrate, alice-calibrate-4 and
alice-confirm-4; docs/algorithms/alice.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.alice.alice_cov import ForwardConfig, IterativeConfig
from alice_il.algorithms.alice.ratio_config import CovConfig
from alice_il.algorithms.alice.sections import candidates
from alice_il.algorithms.api import TrainInputs, TrainResult, algorithm
from alice_il.algorithms.bc import BCConfig, held_out_bc
from alice_il.algorithms.sections import iterates
from alice_il.data import rollout
from alice_il.metrics import action_errors
from alice_il.types import Policy

# The candidates' losses and loops, the ratio functions and the policies (torch) are imported where
# they are used: this module and its config import without torch, so the command line checks a
# run's params before torch is imported.

#: The criterion the forward candidate and the α choice are compared by (higher wins).
CRITERION = "coverage_t"


@dataclass(frozen=True)
class AliceConfig:
    """ALICE's settings: the iterative candidate's (α by validation), the ratio's, the coverage
    gate's and the forward candidate's."""

    alpha_grid: tuple[float, ...] = (0.0, 0.5, 1.0)
    """Candidate α values, increasing, the first 0 (BC's weighting, the fallback); each seed's
    criterion (the held-out loss weighted by r̂**alpha_eval of the candidate's own roll-outs) picks one."""
    alpha_eval: float = 1.0
    """The α-selection criterion weighs held-out rows by r̂**alpha_eval (the same for every candidate)."""
    iterations: int = 4
    """N: weighted refits after the BC start of each α candidate (iterates 0..N are scored)."""
    episodes: int = 10
    """Learner roll-out episodes per iteration and seed (and of each candidate's scoring roll-outs)."""
    warm_start: bool = False
    """Refits start from the BC start's initialisation (with uniform weights: the BC start itself);
    True: from the previous iterate (needs ``refit_all = false``)."""
    selection: str = "val-weighted"
    """Which iterate of each α candidate is scored: val-weighted | val | return | last (as alice-cov's)."""
    min_coverage: float = 0.5
    """Below this coverage of the BC start's roll-out states by the demonstrations: the BC start (0: off)."""
    refit_all: bool = True
    """The chosen candidate fitted again on all demonstrations (the BC start: the library's BC);
    false: returned as fitted on the 80% not held out."""
    ratio: str = "logistic"
    """Ratio estimator: logistic (on degree-2 polynomial features) | mlp | rulsif (``alice_il.density``)."""
    ratio_on: str = "state"
    """Ratio input of the iterative candidate: "state" (simulator state) or "obs" (the learner's masked observation)."""
    clip: float | None = 20.0
    """Cap on max(w) / mean(w) (``density.weights``); None = no clipping."""
    self_normalize: bool = True
    """Rescale each fit's weights to mean 1 over the seed's expert rows."""
    forward_options: dict = field(default_factory=dict)
    """Overrides of the forward candidate's ``ForwardConfig`` settings (e.g. {"episodes": 10})."""
    bc: BCConfig = field(default_factory=held_out_bc)
    """The learner class, the optimisation settings and the validation split (set by the run; 20%
    of the demonstration trajectories held out for the criteria)."""

    def check(self) -> None:
        self.iterative().check()
        forward_config(self).check()

    def iterative(self) -> IterativeConfig:
        """The iterative candidate's settings (α by validation, ``alpha_selection = "val-weighted"``)."""
        own = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "forward_options"}
        return IterativeConfig(**own, alpha_selection="val-weighted")


@algorithm("alice", config=AliceConfig, needs={"demos", "sim_state"},
           no_state_hint="use alice-cov with --param ratio_on=obs (a density ratio on observations)",
           val_fraction=0.2, smoke_params={"iterations": 1, "episodes": 3,
                                         "forward_options": {"episodes": 3, "steps_per_t": 5, "horizon": 20}}, report_sections=(iterates, candidates))
def train(task: TrainInputs, cfg: AliceConfig) -> TrainResult:
    """ALICE (recommended default): ALICE-Cov iterative, α ∈ {0, 0.5, 1} by validation, or the forward
    policy where its roll-outs are better covered; BC where uncovered; the choice refitted on all demonstrations."""
    from alice_il.algorithms.alice.cov import CovLoss
    from alice_il.algorithms.alice.iterative import iterative

    icfg = cfg.iterative()
    res = iterative(task, CovLoss(task, icfg), "alice: iterative candidates")
    res = _with_forward(task, cfg, icfg, res)
    for m in res.members:
        _info(m.policy)["algo"] = "alice"
    return res


def forward_config(cfg: AliceConfig, val_fraction: float | None = None) -> ForwardConfig:
    """The forward candidate's settings: ALICE-Cov forward's defaults with this run's ratio settings
    (α = 1) and learner; ``val_fraction`` overrides the learner's split (0: the refit on everything)."""
    shared: dict[str, Any] = {f.name: getattr(cfg, f.name) for f in fields(CovConfig) if f.name != "alpha"}
    bc = cfg.bc if val_fraction is None else replace(cfg.bc, val_fraction=val_fraction)
    names = {f.name for f in fields(ForwardConfig)} - set(shared) - {"bc", "alpha"}
    for k in cfg.forward_options:
        if k not in names:
            raise ValueError(f"forward_options: unknown key {k!r}; ALICE-Cov forward's own settings: {', '.join(sorted(names))}")
    return ForwardConfig(**shared, alpha=1.0, **cfg.forward_options, bc=bc)


def _info(policy: Policy) -> dict[str, Any]:
    """The ``info`` of one of ALICE's policies (a learner or a time-indexed policy)."""
    from alice_il.policies import LearnerPolicy
    from alice_il.policies.nonstationary import TimeIndexedPolicy

    assert isinstance(policy, (LearnerPolicy, TimeIndexedPolicy))
    return policy.info


def _subset(task: TrainInputs, members: list[int]) -> TrainInputs:
    """``task`` with only the given members (seeds train independently: no other seed changes)."""
    return replace(task, members=tuple(task.members[m] for m in members))


def _with_forward(task: TrainInputs, cfg: AliceConfig, icfg: IterativeConfig, res: TrainResult) -> TrainResult:
    """Train the forward candidate on every seed the coverage gate left open (a gated seed keeps its
    BC start), score it and the seed's α choice (both as fitted on the same 80%) by one procedure,
    and return the forward policy where its criterion is strictly better."""
    from alice_il.algorithms.alice.cov_stages import CovStages
    from alice_il.algorithms.alice.forward import forward

    open_ = []
    for m, tm in enumerate(res.members):
        if not tm.info["coverage_gate"]:
            open_.append(m)
            continue
        tm.info.update({"candidate": "iterative", "candidate_criterion": CRITERION})
        _info(tm.policy).update(tm.info)
    if not open_:
        return res
    fwd = forward(task, CovStages(_subset(task, open_), forward_config(cfg)), "alice: forward candidate")
    scorer = _Scorer(task, icfg)
    won = []
    for j, m in enumerate(open_):
        info = res.members[m].info
        iterative_ = res.members[m].also_evaluate[f"alpha_{info['alpha_selected']:g}"]  # the α choice as fitted on 80%
        it, fw = scorer.score(m, iterative_, 0), scorer.score(m, fwd.members[j].policy, 1)
        win = bool(fw[CRITERION] > it[CRITERION])  # NaN never wins
        info.update({"candidate": "forward" if win else "iterative", "candidate_criterion": CRITERION,
                     "iterative_score": it, "forward_score": fw,
                     "env_steps": int(info["env_steps"] + fwd.members[j].info["env_steps"])})
        res.members[m].also_evaluate["forward"] = fwd.members[j].policy
        if win:
            won.append(j)
    final = [tm.policy for tm in fwd.members]
    if won and cfg.refit_all:
        sub = forward(task, CovStages(_subset(task, [open_[j] for j in won]), forward_config(cfg, val_fraction=0.0)),
                      "alice: forward refit")
        for i, j in enumerate(won):
            final[j] = sub.members[i].policy
    for j, m in enumerate(open_):
        tm = res.members[m]
        if j in won:
            tm.info.update({k: v for k, v in fwd.members[j].info.items() if k not in ("expert_queries", "env_steps")})
            tm.policy = final[j]
        _info(tm.policy).update(tm.info)
    return res


class _Scorer:
    """One query-free score for any candidate policy of a seed, from its own roll-outs
    (``episodes``). On the seed's held-out expert rows (each under the policy of its time step):
    the base loss and the action disagreement, weighted by r̂**alpha_eval of a ratio fitted between
    the roll-out states and the seed's expert states (``loss``, ``error``) or of a time-aware ratio
    r̂(s, t) on (state, t / T) rows (``loss_t``, ``error_t``: a time-indexed policy acts by t, so its
    loss depends on (s, t)), with the iterative criterion's clip and self-normalisation; and the
    coverage of the roll-out states by the demonstrations' support (``coverage``, and on (s, t / T)
    rows ``coverage_t``) — importance weights on expert rows cannot see states the expert never
    visited, the coverage can. ``coverage_h`` counts the covered (s, t / T) rows over
    Σ_episodes max(length, L), L the seed's shortest demonstration: steps an episode did not reach
    although every demonstration did are uncovered (``coverage_t`` ignores them, so it favours a
    candidate that falls early, where the states are the best covered); ``steps`` is the roll-outs'
    mean length."""

    def __init__(self, task: TrainInputs, cfg: IterativeConfig) -> None:
        from alice_il.algorithms.alice.ratio import expert_rows, ratio_inputs

        self.task, self.cfg = task, cfg
        self.pcfg = cfg.bc.policy.resolved(task.space)
        self.rows = r = expert_rows(task.demos, task.seeds, self.pcfg, task.space, cfg.bc.val_fraction)
        self.ex = {th: ratio_inputs(r.obs, r.states, r.t, cfg, self.pcfg, task.space, time_horizon=th)
                   for th in (None, r.horizon)}

    def score(self, m: int, policy: Policy, k: int) -> dict[str, float]:
        """Candidate ``k``'s score fields (class docstring) and the mean return of its roll-outs."""
        from alice_il.algorithms.alice.ratio import (
            cov_weights,
            ratio_inputs,
            row_losses,
            row_outputs,
            trajectory_rows,
        )
        from alice_il.density import weights
        from alice_il.density.support import coverage
        from alice_il.policies import LearnerPolicy
        from alice_il.policies.heads import greedy
        from alice_il.policies.nonstationary import TimeIndexedPolicy

        task, cfg, rows, pool = self.task, self.cfg, self.rows, self.rows.pool
        seed = task.seeds[m]
        trajs = rollout(task.env_id, policy, cfg.episodes, seed=streams.reset_seed(seed, "cov-score-rollout", k),
                        env_kwargs=task.env_kwargs, record_states=cfg.ratio_on == "state")
        v = pool.val_idx[m]
        loss, err = np.zeros(len(v)), np.zeros(len(v))
        for t in np.unique(rows.t[v]):
            at = rows.t[v] == t
            p_t = policy.at(int(t)) if isinstance(policy, TimeIndexedPolicy) else policy
            assert isinstance(p_t, LearnerPolicy)
            loss[at] = row_losses(p_t, pool.X[v[at]], pool.Y[v[at]])
            acts = greedy(row_outputs(p_t, pool.X[v[at]]), p_t.cfg, p_t.space)
            err[at] = action_errors(np.asarray(acts), np.asarray(pool.Y[v[at]]), task.space)[0]
        lo, ls, lt = trajectory_rows(trajs)
        mine = np.flatnonzero(rows.member == m)
        lengths = np.array([len(tr) for tr in trajs])
        reach = min(len(tr) for tr in task.demos[m])
        out = {"rollout_return": float(np.mean([tr.ret for tr in trajs])), "steps": float(lengths.mean())}
        for th, sfx in ((None, ""), (rows.horizon, "_t")):
            lx, ex = ratio_inputs(lo, ls, lt, cfg, self.pcfg, task.space, time_horizon=th), self.ex[th]
            _, ratio, _ = cov_weights(lx, ex[mine], replace(cfg, alpha=1.0),
                                      seed=streams.reset_seed(seed, "cov-score-ratio", k, th is not None))
            wc = np.zeros(len(pool.X))
            wc[mine] = weights(ratio, alpha=cfg.alpha_eval, clip=cfg.clip, self_normalize=cfg.self_normalize)
            w = wc[v]
            ok = len(v) and w.sum() > 0
            out["loss" + sfx] = float((loss * w).sum() / w.sum()) if ok else math.nan
            out["error" + sfx] = float((err * w).sum() / w.sum()) if ok else math.nan
            out["coverage" + sfx] = coverage(lx, ex[pool.train_idx[m]], ex[v]) if len(v) else math.nan
        out["coverage_h"] = out["coverage_t"] * lengths.sum() / np.maximum(lengths, reach).sum()
        return out

