"""DAgger (Ross, Gordon & Bagnell 2011): the interactive upper bound.

    π̂⁰ ← BC on the demonstrations (the β = 1 round: data from the expert itself)
    for i = 1 … N:
        roll out the β-mixture: at every step execute the expert's action with probability βᵢ,
        else the learner's (a fresh coin per step and episode)
        the expert labels every visited state            (one expert query per state)
        D ← D ∪ those (state, label) rows                (aggregated in memory)
        π̂ⁱ ← fit on D (warm start from π̂ⁱ⁻¹, or from scratch)
    return π̂ᴺ   (select="last"; select="mismatch": the iterate π̂ⁱ whose own actions disagreed least
                 with the expert's labels on its round's states — π̂ᴺ is then rolled out too)

Seeds train as one seed-batched fit per round (``fit_policies``); every member has its own
aggregated dataset and validation split (whole trajectories; a new trajectory's split is drawn
once, when it joins D). ``expert_queries`` counts labelled states of the DAgger roll-outs: the
expert is called once per visited state, and that one answer is both the mixture's expert
action and the label; the cached demonstrations are not counted. Roll-outs carry no
demonstrator noise.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm.auto import tqdm

from alice_il import seeds as streams
from alice_il.algorithms.api import Trained, TrainInputs, TrainResult, algorithm
from alice_il.algorithms.iterates import run_iterates, select_iterate
from alice_il.data import rollout
from alice_il.envs import Space
from alice_il.learner_config import PolicyConfig, features
from alice_il.types import Policy, Trajectory, flatten

if TYPE_CHECKING:
    from alice_il.policies import LearnerPolicy

# fit_policies (torch) is imported where it is called, as in bc.py: the config imports without torch


# ---- β schedules: round i = 1 … N -> probability of executing the expert's action ----------
@dataclass(frozen=True)
class ConstantBeta:
    beta: float = 0.0

    def __call__(self, i: int) -> float:
        return self.beta


@dataclass(frozen=True)
class LinearBeta:
    """β decreases linearly from ``start`` at round 1 to 0 at round ``rounds``."""

    start: float = 1.0
    rounds: int = 5

    def __call__(self, i: int) -> float:
        return self.start * max(0.0, 1.0 - (i - 1) / max(self.rounds - 1, 1)) if self.rounds > 1 else 0.0


@dataclass(frozen=True)
class ExponentialBeta:
    """β_i = start · decay^(i−1) (Ross et al.'s β_i = p^(i−1) with start = 1)."""

    start: float = 0.5
    decay: float = 0.5

    def __call__(self, i: int) -> float:
        return self.start * self.decay ** (i - 1)


BETAS = ("constant", "linear", "exponential")
DAGGER_SELECT = ("last", "mismatch")
ROUND_BUDGETS = ("full", "proportional")


@dataclass(frozen=True)
class DaggerConfig:
    """DAgger settings."""

    rounds: int = 5
    """N: roll-out / label / retrain rounds after the BC start."""
    episodes: int = 10
    """β-mixture roll-out episodes per round and seed."""
    beta: str = "exponential"
    """β schedule: constant (β = beta_start) | linear (beta_start → 0) | exponential."""
    beta_start: float = 0.5
    """β at round 1."""
    beta_decay: float = 0.5
    """Exponential schedule's factor per round."""
    warm_start: bool = True
    """Retrain from the previous round's policy (True) or from scratch (False)."""
    round_steps: int | None = None
    """Gradient steps per retrain (None: set by ``round_budget``)."""
    round_budget: str = "full"
    """Retrain budget when ``round_steps`` is None: full (``bc.fit.steps`` every round) |
    proportional (``bc.fit.steps`` × the round's new trajectories / the demonstration trajectories,
    ⌈steps · episodes / demos⌉, at most ``bc.fit.steps``: 4000 per round at 10 episodes and 25
    demonstrations, half of the default's gradient steps in all)."""
    select: str = "last"
    """Which iterate is returned: last (π̂ᴺ, Ross et al.'s practice) | mismatch (the iterate whose own
    actions disagreed least with the expert's labels on the states of its round's roll-outs — for
    continuous actions the mean distance to the label; one more round of roll-outs for π̂ᴺ, counted
    as expert queries)."""
    reference: bool = False
    """Marks this configuration as its setting's reference DAgger (the upper bound of "gap closed"
    in reports); no effect on training."""

    def schedule(self) -> ConstantBeta | LinearBeta | ExponentialBeta:
        if self.beta == "constant":
            return ConstantBeta(self.beta_start)
        if self.beta == "linear":
            return LinearBeta(self.beta_start, self.rounds)
        if self.beta == "exponential":
            return ExponentialBeta(self.beta_start, self.beta_decay)
        raise ValueError(f"unknown beta schedule {self.beta!r}; choose one of {BETAS}")

    def check(self) -> None:
        from alice_il.types import ConfigError, check_choice, check_range

        self.schedule()
        check_choice("select", self.select, DAGGER_SELECT)
        check_range("beta_start", self.beta_start, 0, 1)
        check_range("beta_decay", self.beta_decay, 0, 1)
        check_range("rounds", self.rounds, 0, 1000, integer=True)
        check_range("episodes", self.episodes, 1, 100_000, integer=True)
        check_choice("round_budget", self.round_budget, ROUND_BUDGETS)
        if self.round_steps is not None:
            check_range("round_steps", self.round_steps, 1, 100_000_000, integer=True)
            if self.round_budget != "full":
                raise ConfigError(f"round_steps = {self.round_steps} and round_budget = {self.round_budget!r} both set "
                                  "the retrain budget; set only one of them")

    def retrain_steps(self, bc_steps: int, demos: int) -> int:
        """Gradient steps per retrain for a BC budget of ``bc_steps`` and ``demos`` demonstration
        trajectories per member."""
        if self.round_steps is not None:
            return self.round_steps
        if self.round_budget == "proportional":
            return max(1, min(bc_steps, math.ceil(bc_steps * self.episodes / max(demos, 1))))
        return bc_steps


@dataclass
class MixturePolicy:
    """Executes the expert's action with probability ``beta`` per row and step, else the learner's.

    It is also the roll-out's labeler: ``label(obs)`` on the batch just acted on returns the
    expert labels already computed for it, so each visited state costs one expert call.
    """

    learner: Policy
    expert: Any
    beta: float
    seed: int
    history: int = field(init=False)
    rng: np.random.Generator = field(init=False)
    _last: tuple[np.ndarray, np.ndarray] | None = field(init=False, default=None)
    disagreement: float = field(init=False, default=0.0)  # Σ over visited states of the learner's own action vs the label
    visited: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.history = self.learner.history
        self.rng = streams.rng(self.seed, "dagger-mixture")

    def act(self, obs: np.ndarray, prev_actions: np.ndarray, t: np.ndarray) -> np.ndarray:
        a = np.asarray(self.learner.act(obs, prev_actions, t))
        e = np.asarray(self.expert.label(obs))
        self._last = (obs, e)
        gap = (a != e) if a.ndim == 1 else np.linalg.norm(a - e, axis=-1)
        self.disagreement += float(np.sum(gap))
        self.visited += len(obs)
        if self.beta <= 0:
            return a
        use = self.rng.random(len(obs)) < self.beta
        return np.where(use.reshape((-1,) + (1,) * (a.ndim - 1)), e.astype(a.dtype), a)

    def label(self, obs: np.ndarray) -> np.ndarray:
        if self._last is not None and self._last[0] is obs:
            return self._last[1]
        return np.asarray(self.expert.label(obs))


def rollout_seed(seed: int, rnd: int) -> int:
    """Reset seeds of DAgger roll-outs: disjoint from demonstration and evaluation seeds."""
    return streams.reset_seed(seed, "dagger-rollout", rnd)


def _split(n_trajs: int, seed: int, tag: int, val_fraction: float) -> np.ndarray:
    """A boolean 'is validation' per trajectory, drawn once (seeded by member and round)."""
    if val_fraction <= 0 or n_trajs == 0:
        return np.zeros(n_trajs, dtype=bool)
    rng = streams.rng(seed, "dagger-split", tag)
    n_val = int(round(val_fraction * n_trajs))
    if n_trajs >= 2:
        n_val = min(max(n_val, 1), n_trajs - 1)
    is_val = np.zeros(n_trajs, dtype=bool)
    is_val[rng.permutation(n_trajs)[:n_val]] = True
    return is_val


@dataclass
class _Data:
    """One member's aggregated dataset D (feature, label and is-validation blocks, one per joining
    batch of trajectories) and the states its roll-outs had labelled."""

    x: list[np.ndarray] = field(default_factory=list)
    y: list[np.ndarray] = field(default_factory=list)
    val: list[np.ndarray] = field(default_factory=list)
    queries: int = 0

    def add(self, trajs: list[Trajectory], seed: int, tag: int, pcfg: PolicyConfig, space: Space,
            val_fraction: float) -> None:
        """Aggregate ``trajs`` into D; each trajectory's train/validation split is drawn once, here."""
        tx = flatten(trajs, history=pcfg.history)
        self.x.append(features(tx.obs, tx.prev_acts, pcfg, space))
        self.y.append(tx.labels)
        self.val.append(_split(len(trajs), seed, tag, val_fraction)[tx.traj])


def _pool(data: Sequence[_Data]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Every member's D stacked, with each member's train and validation rows."""
    X = np.concatenate([x for d in data for x in d.x])
    Y = np.concatenate([y for d in data for y in d.y])
    tr, va, off = [], [], 0
    for d in data:
        v = np.concatenate(d.val)
        tr.append(off + np.flatnonzero(~v))
        va.append(off + np.flatnonzero(v))
        off += len(v)
    return X, Y, tr, va


def _demo_count(task: TrainInputs, cfg: DaggerConfig) -> int:
    """The members' number of demonstration trajectories (one number: the seeds share one fit,
    and a seed's rows must not depend on which seeds it is batched with)."""
    counts = {len(mem.demos) for mem in task.members}
    if len(counts) > 1 and cfg.round_budget == "proportional" and cfg.round_steps is None:
        raise ValueError(f"dagger round_budget = 'proportional' needs the same number of demonstrations per seed; "
                         f"got {sorted(counts)}; give every seed as many, or set round_steps")
    return max(counts, default=0)


def _round_row(r: int, seed: int, data: _Data, mix: MixturePolicy, trajs: list[Trajectory],
               space: Space) -> dict[str, Any]:
    """The history row of one member's round-``r`` roll-outs."""
    mismatch = float(np.mean(np.concatenate([t.acts != t.labels for t in trajs]))) if space.discrete else math.nan
    return {"round": r, "seed": seed, "beta": mix.beta, "charts/rollout_return": float(np.mean([t.ret for t in trajs])),
            "charts/rollout_mismatch": mismatch, "charts/learner_disagreement": mix.disagreement / max(mix.visited, 1),
            "charts/dataset_rows": int(sum(len(x) for x in data.x)), "expert_queries": int(data.queries)}


def _rounds(task: TrainInputs, cfg: DaggerConfig, data: list[_Data], start: list[LearnerPolicy],
            t0: float) -> tuple[list[list[LearnerPolicy]], list[dict[str, Any]]]:
    """Rounds 1 … N from the BC start: every iterate (one policy per member) and the history."""
    from alice_il.algorithms.fit import fit_policies, learners

    pcfg, space, val_fraction = task.bc.policy.resolved(task.space), task.space, task.bc.val_fraction
    beta = cfg.schedule()
    refit_cfg = replace(task.bc.fit, steps=cfg.retrain_steps(task.bc.fit.steps, _demo_count(task, cfg)))
    history: list[dict[str, Any]] = []
    bar = tqdm(total=cfg.rounds, desc="dagger", disable=None if task.progress else True, leave=False)

    def roll_out(i: int, policies: list[LearnerPolicy]) -> None:  # round r = i + 1 rolls out π̂ⁱ
        r, t_round, steps = i + 1, time.perf_counter(), 0
        b = float(beta(r))
        for mem, d, policy in zip(task.members, data, policies):
            mix = MixturePolicy(policy, mem.expert, b, seed=streams.reset_seed(mem.seed, "dagger-mixture", r))
            trajs = rollout(task.env_id, mix, cfg.episodes, seed=rollout_seed(mem.seed, r), env_kwargs=task.env_kwargs,
                            labeler=mix)
            n = sum(len(t) for t in trajs)
            d.queries += n
            steps += n
            d.add(trajs, mem.seed, r, pcfg, space, val_fraction)
            history.append(_round_row(r, mem.seed, d, mix, trajs, space))
        for h in history[-len(data):]:
            h.update({"time/rollout_s": time.perf_counter() - t_round, "time/fit_s": math.nan, "time/round_env_steps": steps})

    def retrain(i: int, policies: list[LearnerPolicy]) -> list[LearnerPolicy]:
        t_fit = time.perf_counter()
        res = fit_policies(*_pool(data), task.seeds, pcfg, space, refit_cfg, init=policies if cfg.warm_start else None,
                           progress=task.progress, desc=f"dagger: round {i + 1}")
        for h in history[-len(data):]:
            h.update({"time/fit_s": time.perf_counter() - t_fit, "time/total_s": time.perf_counter() - t0})
        bar.update(1)
        return learners(res)

    iterates = run_iterates(start, cfg.rounds, roll_out, retrain, visit_last=cfg.select != "last")
    bar.close()
    return iterates, history


def _trained(m: int, seed: int, cfg: DaggerConfig, data: _Data, iterates: list[list[LearnerPolicy]],
             history: list[dict[str, Any]]) -> Trained:
    """Member ``m``'s selected iterate and its row info: per-round returns, mismatch, disagreement, β."""
    rounds = [h for h in history if h["seed"] == seed]
    pick = select_iterate([h["charts/learner_disagreement"] for h in rounds], "lowest") if cfg.select == "mismatch" \
        else cfg.rounds
    p = iterates[pick][m]
    p.info.update({"algo": "dagger", "expert_queries": int(data.queries), "rounds": cfg.rounds, "selected_iterate": pick})
    return Trained(p, {"round_returns": [h["charts/rollout_return"] for h in rounds],
                       "round_mismatch": [h["charts/rollout_mismatch"] for h in rounds],
                       "round_disagreement": [h["charts/learner_disagreement"] for h in rounds],
                       "round_betas": [h["beta"] for h in rounds]})


@algorithm("dagger", config=DaggerConfig, needs={"demos", "expert"}, smoke_params={"rounds": 2, "episodes": 2}, role="reference")
def train(task: TrainInputs, cfg: DaggerConfig) -> TrainResult:
    """DAgger from each seed's demonstrations, labelling every visited state with the seed's expert."""
    from alice_il.algorithms.fit import fit_policies, learners

    cfg.check()
    pcfg = task.bc.policy.resolved(task.space)
    data = [_Data() for _ in task.members]
    for d, mem in zip(data, task.members):
        d.add(mem.demos, mem.seed, 0, pcfg, task.space, task.bc.val_fraction)
    t0 = time.perf_counter()
    start = fit_policies(*_pool(data), task.seeds, pcfg, task.space, task.bc.fit, progress=task.progress,
                         desc="dagger: bc start")
    iterates, history = _rounds(task, cfg, data, learners(start), t0)
    return TrainResult([_trained(m, mem.seed, cfg, d, iterates, history)
                        for m, (mem, d) in enumerate(zip(task.members, data))], history)
