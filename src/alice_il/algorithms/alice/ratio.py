"""What the ratio-weighted losses share: the rows of expert data with their ratio inputs, the step
"fit a density ratio between learner and expert samples → weights on expert rows", and a
policy's base loss on pool rows.

The ratio input is, by default, the **simulator state** (``ratio_on="state"``: recorded in the
demonstrations as ``Trajectory.states`` and by learner roll-outs with ``record_states=True``).
``ratio_on="obs"`` uses the learner's own view of the observation (hidden indices dropped); a
weight that is a function of the policy's input cannot change the best action for that input,
so it only acts through capacity limits (docs/algorithms/alice-cov.md) — it is kept as the comparison.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from alice_il.algorithms.bc import Pool, build_pool
from alice_il.density import WeightStats, make_estimator, weight_stats, weights
from alice_il.envs import Space
from alice_il.policies import LearnerPolicy, PolicyConfig, imitation_loss, keep_indices
from alice_il.types import DataError, Trajectory, flatten

# The settings (RatioConfig, CovConfig) live in ratio_config.py, which imports no torch.


class RatioSettings(Protocol):
    """What the ratio functions read of a config (``CovConfig``, or ALICE-Cov-FAIL's, whose ratio is
    always on simulator states and self-normalised)."""

    @property
    def alpha(self) -> float: ...
    @property
    def ratio(self) -> str: ...
    @property
    def clip(self) -> float | None: ...
    @property
    def ratio_on(self) -> str: ...
    @property
    def self_normalize(self) -> bool: ...
    def estimator_options(self, seed: int) -> dict[str, Any]: ...


@dataclass
class ExpertRows:
    """All members' expert rows stacked (the ``Pool`` of ``fit_policies``) plus, per row, its
    time step, owner member and ratio inputs."""

    pool: Pool
    t: np.ndarray  # (N,)
    member: np.ndarray  # (N,)
    obs: np.ndarray  # (N, O)
    states: np.ndarray | None  # (N, S)
    horizon: int  # longest demonstration


def expert_rows(
    demo_sets: Sequence[list[Trajectory]], seeds: Sequence[int], pcfg: PolicyConfig, space: Space, val_fraction: float
) -> ExpertRows:
    pool = build_pool(demo_sets, seeds, pcfg, space, val_fraction)
    txs = [flatten(trajs) for trajs in demo_sets]
    has_states = all(tx.states is not None for tx in txs)
    return ExpertRows(
        pool=pool,
        t=np.concatenate([tx.t for tx in txs]),
        member=np.concatenate([np.full(len(tx), m, dtype=np.int64) for m, tx in enumerate(txs)]),
        obs=np.concatenate([tx.obs for tx in txs]),
        states=np.concatenate([tx.states for tx in txs]) if has_states else None,  # type: ignore[misc]
        horizon=max(len(tr) for trajs in demo_sets for tr in trajs),
    )


def ratio_inputs(
    obs: np.ndarray, states: np.ndarray | None, t: np.ndarray, cfg: RatioSettings, pcfg: PolicyConfig, space: Space,
    *, time_horizon: int | None = None,
) -> np.ndarray:
    """Rows (n, d) the ratio is fitted on: state or masked observation, plus t / T if asked."""
    if cfg.ratio_on == "state":
        if states is None:
            raise DataError(
                "ratio_on='state' needs simulator states: collect demonstrations with record_states=True "
                "(the runner does) or use ratio_on='obs'"
            )
        x = np.asarray(states, dtype=np.float64)
    else:
        x = np.asarray(obs, dtype=np.float64)[:, keep_indices(pcfg, space)]
    if time_horizon:
        x = np.concatenate([x, (np.asarray(t, dtype=np.float64) / time_horizon)[:, None]], axis=1)
    return x


def trajectory_rows(trajs: Sequence[Trajectory]) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(obs, states, t) of the states where the policy acted, from roll-outs (t counted from 0)."""
    obs = np.concatenate([tr.obs[:-1] for tr in trajs])
    has = all(tr.states is not None for tr in trajs)
    states = np.concatenate([tr.states[:-1] for tr in trajs]) if has else None  # type: ignore[index]
    t = np.concatenate([np.arange(len(tr), dtype=np.int64) for tr in trajs])
    return obs, states, t


def cov_weights(
    learner_x: np.ndarray, expert_x: np.ndarray, cfg: RatioSettings, seed: int
) -> tuple[np.ndarray, np.ndarray, WeightStats]:
    """Fit r̂ = d_learner / d_expert on the two samples; return (weights on ``expert_x``, raw
    ratio values there, weight statistics incl. ESS)."""
    est = make_estimator(cfg.ratio, **cfg.estimator_options(seed))
    ratio = est.fit(learner_x, expert_x)
    r = np.asarray(ratio(expert_x), dtype=np.float64)
    if not r.sum() > 0:  # degenerate fit (e.g. a bounded RuLSIF ratio that is 0 everywhere)
        r = np.ones_like(r)
    w = weights(r, alpha=cfg.alpha, clip=cfg.clip, self_normalize=cfg.self_normalize)
    return w, r, weight_stats(w, r)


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
