"""Behavioral cloning (BC) and BC with action history (BC+H = ``history=1``).

Fit π(a | view(s_t, a_{t-1..t-k})) to the expert's labels on cached demonstrations by
minimising the base imitation loss; S seeds train together (``fit.fit_policies``), each on its
own demonstration set. By default every demonstration is trained on and the final weights are
returned (the best of the ablations in docs/algorithms/bc.md); ``val_fraction > 0`` holds out whole
trajectories per seed, and each member then returns its best-on-validation checkpoint.

From Python::

    res = bc.train(TrainInputs.from_demos(demo_sets, "CartPole-v1", bc=BCConfig(), seeds=range(3)), NoConfig())
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from alice_il.algorithms.api import NoConfig, Trained, TrainInputs, TrainResult, algorithm
from alice_il.envs import Space
from alice_il.learner_config import FitConfig, PolicyConfig, features
from alice_il.types import Trajectory, check_trajectories, flatten

# The fit (torch) is imported where it is called: this module and its configs import without torch,
# so the command line checks a run's params before torch is imported (the same in dagger and dart).


@dataclass(frozen=True)
class BCConfig:
    """BC / BC+H settings."""

    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Learner class and view (hidden sizes, head, action history k, hidden observation indices)."""
    fit: FitConfig = field(default_factory=FitConfig)
    """Optimisation settings."""
    val_fraction: float = 0.0
    """Fraction of each seed's trajectories held out for best-on-validation checkpointing (0: train
    on all of them and return the final weights — the default, docs/algorithms/bc.md)."""


def held_out_bc() -> BCConfig:
    """The learner settings of algorithms that select by a held-out loss on demonstrations
    (ALICE-Cov): 20% of each seed's trajectories held out."""
    return BCConfig(val_fraction=0.2)


@dataclass
class Pool:
    """Rows of many members' datasets stacked together, with each member's train/val rows."""

    X: np.ndarray
    Y: np.ndarray
    train_idx: list[np.ndarray]
    val_idx: list[np.ndarray]
    offsets: list[int]  # first row of each member's block


def build_pool(
    demo_sets: Sequence[list[Trajectory]], seeds: Sequence[int], pcfg: PolicyConfig, space: Space, val_fraction: float
) -> Pool:
    """Features and labels of each member's demonstrations, split by trajectory per member."""
    from alice_il.algorithms.fit import split_by_trajectory

    Xs, Ys, tr, va, offs = [], [], [], [], []
    off = 0
    for trajs, seed in zip(demo_sets, seeds):
        tx = flatten(trajs, history=pcfg.history)
        Xs.append(features(tx.obs, tx.prev_acts, pcfg, space))
        Ys.append(tx.labels)
        t_idx, v_idx = split_by_trajectory(tx.traj, seed, val_fraction)
        tr.append(t_idx + off)
        va.append(v_idx + off)
        offs.append(off)
        off += len(tx)
    return Pool(np.concatenate(Xs), np.concatenate(Ys), tr, va, offs)


def train_bc(
    demo_sets: Sequence[list[Trajectory]],
    space: Space,
    cfg: BCConfig,
    seeds: Sequence[int],
    *,
    progress: bool = True,
    log_dir: str | Path | None = None,
) -> TrainResult:
    """One BC fit per seed, batched; ``demo_sets[i]`` are the demonstrations of ``seeds[i]``.

    The fit behind ``train`` that other algorithms start from (their BC start); from outside the
    package, call ``train(TrainInputs.from_demos(...), NoConfig())``."""
    from alice_il.algorithms.fit import fit_policies

    if len(demo_sets) != len(seeds):
        raise ValueError(f"got {len(demo_sets)} demonstration sets for {len(seeds)} seeds")
    check_trajectories([tr for trajs in demo_sets for tr in trajs], space)  # shapes and actions fit the env
    pcfg = cfg.policy.resolved(space)
    pool = build_pool(demo_sets, seeds, pcfg, space, cfg.val_fraction)
    name = "bc-h" if pcfg.history else "bc"
    return fit_policies(
        pool.X, pool.Y, pool.train_idx, pool.val_idx, seeds, pcfg, space, cfg.fit,
        progress=progress, log_dir=log_dir, desc=name,
    )


@algorithm("bc", config=NoConfig, needs={"demos"}, smoke_params={}, role="baseline")
def train(task: TrainInputs, cfg: NoConfig) -> TrainResult:
    """Behavioral cloning on each seed's demonstrations (the run's learner settings: ``task.bc``)."""
    res = train_bc(task.demos, task.space, task.bc, task.seeds, progress=task.progress)
    return TrainResult([Trained(m.policy, {"best_val": m.info["best_val"]}) for m in res.members], res.history)


#: BC+H: the same algorithm with the previous action(s) in the learner's input (history >= 1).
train_h = algorithm("bc-h", config=NoConfig, needs={"demos"}, smoke_params={})(train.train)
