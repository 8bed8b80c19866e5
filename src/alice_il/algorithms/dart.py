"""DART (Laskey, Lee, Fox, Dragan & Goldberg 2017): noise injected into the expert's executed
actions, its level fitted to the learner's error.

    D ← the first k of the run's cached demonstrations          (round 0: no DART noise)
    for r = 1 … R:
        π̂ ← BC on D
        e ← π̂'s error against the expert's labels on D's held-out trajectories (expert states)
        noise ← e as demonstrator noise: discrete ε-random actions that change the executed
                action at rate e (ε = e·n/(n−1)); continuous Gaussian σ = e, the RMS action
                error in half-ranges (``alice_il.data.Noise``)
        D ← D ∪ n_r new expert demonstrations with that noise   (executed: noisy; label: the
                expert's intended action, asked through the member's ``CountingExpert``)
    return BC on D

**Budget**: as many expert trajectories as BC gets. With N cached demonstrations (the run's
``demos``), DART uses the first k = round(``first_fraction``·N) of them (1 ≤ k ≤ N − R) and
collects the remaining N − k with noise, split as evenly as possible over the R rounds (earlier
rounds take the remainder): N = 25, R = 3, ``first_fraction`` = 0.4 → 10 + 5 + 5 + 5. The other
N − k cached demonstrations are not used. Every noisy step is labelled once through the
member's ``CountingExpert`` (the runner's ``expert_queries``); the k cached ones are counted
separately in ``dart_demo_labels``, as DAgger does not count its cached demonstrations either.

Seeds train as one seed-batched fit per round (``fit_policies``: rows are batch-independent);
noisy roll-outs are per member, reset seeds from the ``dart-rollout`` stream (``seeds``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm
from alice_il.algorithms.bc import build_pool
from alice_il.data import Noise, rollout
from alice_il.envs import Space
from alice_il.types import ConfigError, Trajectory, check_range, flatten

if TYPE_CHECKING:
    from alice_il.policies import LearnerPolicy

# fit_policies (torch) is imported where it is called, as in bc.py: the config imports without torch


@dataclass(frozen=True)
class DartConfig:
    """DART settings."""

    rounds: int = 3
    """R: noise rounds after the start (each fits BC, estimates the error, collects noisy demos)."""
    first_fraction: float = 0.4
    """Fraction of the trajectory budget (the run's demos) taken from the cached demonstrations
    (the first k = round(first_fraction · demos) of them); the rest is collected with noise."""
    scale: float = 1.0
    """Multiplier on the fitted noise level (1: noise equal to the learner's error; clipped to 1)."""

    def check(self) -> None:
        check_range("rounds", self.rounds, 1, 100, integer=True)
        check_range("first_fraction", self.first_fraction, 0, 1, lo_open=True, hi_open=True)
        check_range("scale", self.scale, 0)


def budget(n_demos: int, cfg: DartConfig) -> list[int]:
    """Trajectories per round, [k, n_1, …, n_R], summing to ``n_demos`` (the BC budget)."""
    if n_demos < cfg.rounds + 1:
        raise ConfigError(f"dart with rounds = {cfg.rounds} needs demos >= {cfg.rounds + 1} (one cached trajectory and "
                          f"one noisy trajectory per round), got {n_demos}; raise demos or lower params.rounds")
    k = min(max(1, round(cfg.first_fraction * n_demos)), n_demos - cfg.rounds)
    q, rem = divmod(n_demos - k, cfg.rounds)
    return [k] + [q + (1 if r < rem else 0) for r in range(cfg.rounds)]


def learner_error(policy: LearnerPolicy, trajs: list[Trajectory], space: Space) -> float:
    """Discrete: the rate at which ``policy`` disagrees with the labels on these trajectories'
    states; continuous: its RMS action error in half-ranges, (high − low) / 2."""
    tx = flatten(trajs, history=policy.history)
    acts = np.asarray(policy.act(tx.obs, tx.prev_acts, tx.t))
    if space.discrete:
        return float(np.mean(acts.reshape(len(tx)) != tx.labels.reshape(len(tx))))
    assert space.low is not None and space.high is not None
    z = (acts.reshape(tx.labels.shape) - tx.labels) / ((space.high - space.low) / 2)
    return float(np.sqrt(np.mean(z.astype(np.float64) ** 2)))


def noise_for(error: float, space: Space, scale: float = 1.0) -> Noise:
    """The demonstrator noise that matches a learner error: ε-random actions with
    ε = error·n/(n−1) (a random action keeps the intended one with probability 1/n, so the
    executed action then differs at rate ``error``), or Gaussian σ = error half-ranges; × scale,
    clipped to 1."""
    if space.discrete:
        n = space.n_actions
        return Noise(eps=min(1.0, scale * error * n / max(n - 1, 1)))
    return Noise(sigma=min(1.0, scale * error))


def _fit(task: TrainInputs, data: list[list[Trajectory]], desc: str) -> tuple[list[LearnerPolicy], list[list[Trajectory]]]:
    """BC on every member's data (one batched fit); returns the policies and each member's
    validation trajectories (the held-out split of this fit)."""
    from alice_il.algorithms.fit import fit_policies, learners

    pcfg = task.bc.policy.resolved(task.space)
    pool = build_pool(data, task.seeds, pcfg, task.space, task.bc.val_fraction)
    res = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, task.seeds, pcfg, task.space, task.bc.fit,
                       progress=task.progress, desc=desc)
    held = []
    for m, trajs in enumerate(data):
        traj_of_row = flatten(trajs).traj
        val = set(traj_of_row[pool.val_idx[m] - pool.offsets[m]].tolist())
        held.append([tr for i, tr in enumerate(trajs) if i in val] or trajs)  # no split: all (training) rows
    return learners(res), held


def _collect(task: TrainInputs, member: Member, noise: Noise, n: int, rnd: int) -> list[Trajectory]:
    """``n`` demonstrations of the member's counting expert with ``noise`` on its executed actions."""
    assert member.expert is not None, "dart needs the expert (needs = {'demos', 'expert'})"
    return rollout(task.env_id, member.expert, n, seed=streams.reset_seed(member.seed, "dart-rollout", rnd),
                   env_kwargs=task.env_kwargs, noise=noise)


@algorithm("dart", config=DartConfig, needs={"demos", "expert"}, smoke_params={"rounds": 2}, min_demos=4)
def train(task: TrainInputs, cfg: DartConfig) -> TrainResult:
    """DART: BC on expert demonstrations with noise injected at the learner's fitted error level."""
    cfg.check()
    plans = [budget(len(m.demos), cfg) for m in task.members]
    data = [list(m.demos[: plan[0]]) for m, plan in zip(task.members, plans)]
    errors: list[list[float]] = [[] for _ in task.members]
    levels: list[list[float]] = [[] for _ in task.members]
    returns: list[list[float]] = [[] for _ in task.members]
    history: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for r in range(1, cfg.rounds + 1):
        policies, held = _fit(task, data, f"dart: fit {r - 1}")
        for m, member in enumerate(task.members):
            err = learner_error(policies[m], held[m], task.space)
            noise = noise_for(err, task.space, cfg.scale)
            new = _collect(task, member, noise, plans[m][r], r)
            data[m] += new
            level = noise.eps if task.space.discrete else noise.sigma
            errors[m].append(err)
            levels[m].append(level)
            returns[m].append(float(np.mean([tr.ret for tr in new])))
            history.append({"round": r, "seed": member.seed, "charts/learner_error": err, "charts/noise": level,
                            "charts/rollout_return": returns[m][-1], "charts/trajectories": len(data[m]),
                            "charts/dataset_rows": int(sum(len(tr) for tr in data[m])),
                            "expert_queries": member.expert.queries if member.expert is not None else 0,
                            "time/total_s": time.perf_counter() - t0})
    policies, held = _fit(task, data, f"dart: fit {cfg.rounds}")
    out = []
    for m in range(len(task.members)):
        final = learner_error(policies[m], held[m], task.space)
        out.append(Trained(policies[m], {
            "dart_errors": errors[m], "dart_noise": levels[m], "dart_final_error": final,
            "dart_trajectories": plans[m], "dart_total_trajectories": int(sum(plans[m])),
            "dart_round_returns": returns[m],
            "dart_noisy_steps": int(sum(len(tr) for tr in data[m][plans[m][0]:])),
            "dart_demo_labels": int(sum(len(tr) for tr in data[m][: plans[m][0]])),
            "dart_noise_kind": "eps" if task.space.discrete else "sigma",
        }))
    return TrainResult(out, history)
