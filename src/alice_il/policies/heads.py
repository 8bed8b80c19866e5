"""The action head: how a network output becomes an action, a density, a sample and a loss.

One place for what every learner, fit and FAIL loss reads off the output layer:

* ``squash(u, low, high)``: the tanh squash of continuous means into the action bounds (NumPy
  or torch, the same expression: the NumPy fast path of ``LearnerPolicy.act`` uses it too);
* ``decode(out, cfg, space)``: output -> (logits or squashed mean, clamped log-std or None);
* ``greedy(out, cfg, space)``: the deployed action (argmax, or the mean), as NumPy;
* ``normal_log_prob(x, mean, std)``: the diagonal Gaussian log-density (NumPy or torch);
* ``log_prob(out, acts, cfg, space)``: log π(a_k | s) of a Gaussian head for K actions per row;
* ``sample(mean, log_std, space, rng, k)``: K Gaussian actions per row (NumPy) and their log-density;
* ``imitation_loss(out, labels, cfg, space)``: the base loss ℓ_cs of the head (CE / MSE / NLL).

The Gaussian's std is ``exp(log_std)`` times half the action range; means are squashed to the
bounds, sampled actions are not (callers clip them before stepping an env).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import torch

from alice_il.envs import Space
from alice_il.learner_config import HEADS as HEADS  # re-exported: alice_il.policies.heads.HEADS

if TYPE_CHECKING:
    from alice_il.policies import PolicyConfig

LOG_STD_RANGE = (-5.0, 2.0)

Array = TypeVar("Array", np.ndarray, torch.Tensor)


def squash(u: Array, low: Array, high: Array) -> Array:
    """Unbounded ``u`` -> ``low + (tanh(u) + 1) / 2 · (high − low)`` (NumPy arrays or tensors)."""
    t = torch.tanh(u) if isinstance(u, torch.Tensor) else np.tanh(u)
    return low + (t + 1) * 0.5 * (high - low)  # type: ignore[no-any-return]


def decode(out: torch.Tensor, cfg: PolicyConfig, space: Space) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Network output -> (greedy action or logits, log_std or None). Continuous means are squashed to bounds."""
    if cfg.head == "categorical":
        return out, None
    d = space.n_actions
    mean = squash(out[..., :d], torch.as_tensor(space.low), torch.as_tensor(space.high))
    if cfg.head == "gaussian":
        return mean, out[..., d:].clamp(*LOG_STD_RANGE)
    return mean, None


def greedy(out: torch.Tensor, cfg: PolicyConfig, space: Space) -> np.ndarray:
    """The deployed action of each output row: argmax (int64) or the squashed mean (float32)."""
    head, _ = decode(out, cfg, space)
    if cfg.head == "categorical":
        return head.argmax(-1).numpy().astype(np.int64)
    return head.numpy().astype(np.float32)


def normal_log_prob(x: Array, mean: Array, std: Array) -> Array:
    """Σ_d log N(x_d; mean_d, std_d) over the last axis (NumPy arrays or tensors, broadcasting)."""
    log = torch.log if isinstance(std, torch.Tensor) else np.log
    z = (x - mean) / std
    return (-0.5 * z**2 - log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)  # type: ignore[no-any-return]


def log_prob(out: torch.Tensor, acts: torch.Tensor, cfg: PolicyConfig, space: Space) -> torch.Tensor:
    """log π(a_k | s) of a Gaussian head for K actions per row: out (..., B, 2d), acts (..., B, K, d) -> (..., B, K)."""
    mean, log_std = decode(out, cfg, space)
    assert log_std is not None and space.low is not None and space.high is not None
    scale = torch.as_tensor((space.high - space.low) / 2, dtype=torch.float32)
    std = torch.exp(log_std) * scale
    return normal_log_prob(acts, mean.unsqueeze(-2), std.unsqueeze(-2))


def sample(mean: np.ndarray, log_std: np.ndarray, space: Space, rng: np.random.Generator,
           k: int) -> tuple[np.ndarray, np.ndarray]:
    """K actions per row from a Gaussian head's decoded (mean, log_std) (n, d), in NumPy:
    (actions (n, K, d) float32, their log-density (n, K) float32). Not clipped to the bounds."""
    assert space.low is not None and space.high is not None
    m = mean[:, None]
    sd = (np.exp(log_std) * ((space.high - space.low) / 2))[:, None]
    a = (m + sd * rng.standard_normal((len(mean), k, space.n_actions))).astype(np.float32)
    return a, normal_log_prob(a, m, sd).astype(np.float32)


def imitation_loss(out: torch.Tensor, labels: torch.Tensor, cfg: PolicyConfig, space: Space) -> torch.Tensor:
    """Per-sample base loss ℓ_cs, shape (..., B): cross-entropy, MSE or Gaussian NLL."""
    head, aux = decode(out, cfg, space)
    if cfg.head == "categorical":
        flat = torch.nn.functional.cross_entropy(head.reshape(-1, head.shape[-1]), labels.reshape(-1), reduction="none")
        return flat.reshape(labels.shape)
    scale = torch.as_tensor((space.high - space.low) / 2)  # type: ignore[operator]
    if cfg.head == "deterministic":
        return (((head - labels) / scale) ** 2).mean(-1)
    assert aux is not None
    z = (head - labels) / (torch.exp(aux) * scale)
    return (0.5 * z**2 + aux).mean(-1)
