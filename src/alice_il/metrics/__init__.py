"""Evaluation: return, normalised score, on-policy expert mismatch, held-out error.

Mismatch for **discrete** actions is the paper's E_{s~d_π}[1{π(s) ≠ π*(s)}], pooled over every
state the learner visits in its evaluation episodes (the expert labels each; those queries are
evaluation-only and never reach training). For **continuous** actions it is the fraction of
visited states where any action dimension differs from the expert's by more than
``CONT_TOL`` = 10% of that dimension's range; ``mismatch_mse`` also reports the mean squared
difference in units of half-ranges, and ``action_distance`` the mean normalised distance
|a − a*| / (high − low) (a graded companion: a 10%-of-range tolerance over 8 action dimensions
reads 0.31 on Ant for a policy at the expert's return).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from alice_il.data.rollout import rollout
from alice_il.envs import Space
from alice_il.types import Policy, Trajectory, flatten

CONT_TOL = 0.1


@dataclass(frozen=True)
class EvalResult:
    return_mean: float
    return_std: float
    returns: np.ndarray
    mismatch: float | None
    mismatch_mse: float | None
    length_mean: float
    action_distance: float | None = None
    """Continuous actions: mean over visited states of |a − a*| / (high − low), averaged over the
    action dimensions — a graded companion of the thresholded mismatch (0 = the expert's action)."""


def action_errors(acts: np.ndarray, labels: np.ndarray, space: Space) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-row 0/1 disagreement, and for continuous actions the scaled squared error."""
    if space.discrete:
        return (acts != labels).astype(np.float64), None
    assert space.low is not None and space.high is not None
    rng = space.high - space.low
    diff = (acts - labels) / rng
    return (np.abs(diff) > CONT_TOL).any(-1).astype(np.float64), ((2 * diff) ** 2).mean(-1)


def mismatch(trajs: list[Trajectory], space: Space) -> tuple[float, float | None]:
    """On-policy mismatch from trajectories whose labels came from the expert."""
    acts = np.concatenate([tr.acts for tr in trajs])
    labels = np.concatenate([tr.labels for tr in trajs])
    err, sq = action_errors(acts, labels, space)
    return float(err.mean()), None if sq is None else float(sq.mean())


def action_distance(trajs: list[Trajectory], space: Space) -> float | None:
    """Continuous: mean |a − a*| / (high − low) over visited states and action dims; None if discrete."""
    if space.discrete:
        return None
    assert space.low is not None and space.high is not None
    acts = np.concatenate([tr.acts for tr in trajs])
    labels = np.concatenate([tr.labels for tr in trajs])
    return float((np.abs(acts - labels) / (space.high - space.low)).mean())


def evaluate(
    policy: Policy,
    env_id: str,
    *,
    n_episodes: int,
    seed: int,
    space: Space,
    expert: Any = None,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = False,
) -> EvalResult:
    """Roll out ``policy``; with ``expert`` also measure the on-policy expert mismatch."""
    trajs = rollout(env_id, policy, n_episodes, seed=seed, env_kwargs=env_kwargs, labeler=expert, progress=progress, desc="eval")
    rets = np.array([tr.ret for tr in trajs])
    mm, mse = mismatch(trajs, space) if expert is not None else (None, None)
    dist = action_distance(trajs, space) if expert is not None else None
    return EvalResult(float(rets.mean()), float(rets.std()), rets, mm, mse, float(np.mean([len(tr) for tr in trajs])), dist)


def heldout_error(policy: Policy, trajs: list[Trajectory], space: Space) -> float:
    """Error of ``policy`` against the expert's labels on (unseen) expert trajectories,
    with the demonstrations' own executed actions as history."""
    tx = flatten(trajs, history=policy.history)
    err, _ = action_errors(np.asarray(policy.act(tx.obs, tx.prev_acts, tx.t)), tx.labels, space)
    return float(err.mean())


def normalized_score(ret: float, expert_ret: float, random_ret: float) -> float:
    """(R − R_random) / (R_expert − R_random): random = 0, expert = 1."""
    denom = expert_ret - random_ret
    return float("nan") if abs(denom) < 1e-9 else float((ret - random_ret) / denom)
