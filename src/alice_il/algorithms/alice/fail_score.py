"""The FAIL losses' expert side and on-policy score: the expert's exact time-bucket embeddings
(of next states, or of consecutive next state–action pairs for the state–action adversary) and
the joint (time bucket, state) MMD² between a policy's own roll-outs and the demonstrations, with
its bootstrap spread over resampled episodes (no reward, no expert)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from alice_il.algorithms.alice.fail_loss import bucket, next_inputs, pair_features
from alice_il.algorithms.alice.mmd import FeatureMap
from alice_il.types import Trajectory


def _group_means(phi: torch.Tensor, g: np.ndarray, n_groups: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(n, D) features and (n,) groups -> group means (G, D) and counts (G,)."""
    gi = torch.from_numpy(np.asarray(g, dtype=np.int64))
    sums = torch.zeros(n_groups, phi.shape[-1]).index_add_(0, gi, phi)
    cnt = torch.zeros(n_groups).index_add_(0, gi, torch.ones(len(gi)))
    return sums / cnt.clamp_min(1).unsqueeze(-1), cnt


def next_pairs(trajs: Sequence[Trajectory]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The expert's consecutive (next state, next action) pairs: kernel inputs of s*_{t+1} (n, dz), the
    label a*_{t+1} (the expert's intended action there) and t, for every t with a label at t + 1."""
    z, t = next_inputs(trajs)
    last = np.cumsum([len(tr) for tr in trajs]) - 1  # transition into the final state: no next action
    keep = np.ones(len(t), dtype=bool)
    keep[last] = False
    a = np.concatenate([tr.labels[1:] for tr in trajs]).astype(np.int64)
    return z[keep], a, t[keep]


def expert_embeddings(fmap: FeatureMap, expert_z: Sequence[np.ndarray], expert_t: Sequence[np.ndarray], horizon: int,
                      n_buckets: int, expert_a: Sequence[np.ndarray] | None = None,
                      n_actions: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per member: exact bucket embeddings μ_E,b (S, G, D), which buckets have rows (S, G), and the
    joint embeddings p_E(b) μ_E,b used by the on-policy MMD (S, G, D). With ``expert_a`` (the next
    actions of the pairs, ``next_pairs``) the features are the state–action ones, φ(s', a') (D·A)."""
    mus, has, joint = [], [], []
    for s, (z, t) in enumerate(zip(expert_z, expert_t)):
        phi = fmap(torch.from_numpy(z).expand(len(fmap.mean), -1, -1))[s]
        if expert_a is not None:
            onehot = torch.nn.functional.one_hot(torch.from_numpy(expert_a[s]), n_actions).to(phi.dtype)
            phi = pair_features(phi, onehot)
        mu, cnt = _group_means(phi, bucket(t, horizon, n_buckets), n_buckets)
        mus.append(mu)
        has.append(cnt > 0)
        joint.append(mu * (cnt / cnt.sum()).unsqueeze(-1))
    return torch.stack(mus), torch.stack(has), torch.stack(joint)


def onpolicy_mmd2(fmap: FeatureMap, s: int, trajs: Sequence[Trajectory], joint_e: torch.Tensor, horizon: int,
                  n_buckets: int) -> float:
    """Joint (time bucket, state) MMD² between a policy's own roll-out transitions and the demos:
    Σ_b ‖p_L(b) μ_L,b − p_E(b) μ_E,b‖² with p(b) the share of each sample's states in bucket b (a
    roll-out that fails early is far from demonstrations that do not). No reward, no expert."""
    phi, g = _rollout_features(fmap, s, trajs, horizon, n_buckets)
    return _joint_mmd2(phi, g, joint_e, n_buckets)


def onpolicy_mmd2_bootstrap(fmap: FeatureMap, s: int, trajs: Sequence[Trajectory], joint_e: torch.Tensor,
                            horizon: int, n_buckets: int, rng: np.random.Generator,
                            n_boot: int) -> tuple[float, np.ndarray]:
    """``onpolicy_mmd2`` and the same MMD² on ``n_boot`` resamples (with replacement) of the roll-out
    episodes — its sampling spread (n_boot,) — from one pass of the feature map. The joint embedding
    of a resample is its episodes' bucket sums over its number of transitions, as in the point estimate."""
    phi, g = _rollout_features(fmap, s, trajs, horizon, n_buckets)
    n_ep, dim = len(trajs), phi.shape[-1]
    episode = np.repeat(np.arange(n_ep), [len(tr) for tr in trajs])
    cell = torch.from_numpy(episode * n_buckets + g)
    sums = torch.zeros(n_ep * n_buckets, dim, dtype=phi.dtype).index_add_(0, cell, phi).view(n_ep, n_buckets, dim)
    lengths = torch.tensor([float(len(tr)) for tr in trajs], dtype=phi.dtype)
    draws = torch.from_numpy(rng.integers(0, n_ep, size=(n_boot, n_ep)))
    times = torch.zeros(n_boot, n_ep, dtype=phi.dtype).scatter_add_(1, draws, torch.ones(n_boot, n_ep, dtype=phi.dtype))
    joint = torch.einsum("be,egd->bgd", times, sums) / (times @ lengths)[:, None, None]
    boot = ((joint - joint_e) ** 2).sum((1, 2)).numpy().astype(np.float64)
    return _joint_mmd2(phi, g, joint_e, n_buckets), boot


def _rollout_features(fmap: FeatureMap, s: int, trajs: Sequence[Trajectory], horizon: int,
                      n_buckets: int) -> tuple[torch.Tensor, np.ndarray]:
    """Member ``s``'s features of the roll-outs' next states (n, D) and each transition's time bucket (n,)."""
    z, t = next_inputs(trajs)
    return fmap(torch.from_numpy(z).expand(len(fmap.mean), -1, -1))[s], bucket(t, horizon, n_buckets)


def _joint_mmd2(phi: torch.Tensor, g: np.ndarray, joint_e: torch.Tensor, n_buckets: int) -> float:
    mu, cnt = _group_means(phi, g, n_buckets)
    joint = mu * (cnt / cnt.sum()).unsqueeze(-1)
    return float(((joint - joint_e) ** 2).sum())
