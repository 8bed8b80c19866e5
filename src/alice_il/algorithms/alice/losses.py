"""Losses as composable pieces (Acme-style factories).

A **loss** here is a callable ``loss(out, labels, w) -> per_row`` on a batch of rows:

* ``out``     (..., B, out_dim) network outputs (S members stacked in front, or one member),
* ``labels``  (..., B, *A) expert labels,
* ``w``       (..., B) per-row weights or ``None``,
* returns     (..., B) per-row loss. A loss that *uses* ``w`` multiplies it in itself, so the
  caller just averages (``fit_policies`` trains on the minibatch mean and validates with
  sum / sum(w)).

``base(pcfg, space)`` is the plain imitation loss ℓ_cs (cross-entropy / MSE / Gaussian NLL, see
``alice_il.policies.imitation_loss``); it ignores ``w``. ``cov(inner)`` is ALICE-Cov's Loss 1:
``r̂(s*) · inner``, where the weights are the (tempered, clipped, self-normalised) density
ratio d_π̂/d_π* at each expert sample — see ``alice_il.density.weights``. Further wrappers
(the FAIL losses) plug in the same way: take a loss or the pieces they need, return a loss.

    loss = cov(base(pcfg, space))
    fit_policies(X, Y, ..., weights=W, loss=loss)
"""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Protocol

import numpy as np
import torch

from alice_il.envs import Space
from alice_il.policies import PolicyConfig, imitation_loss


class Loss(Protocol):
    def __call__(self, out: torch.Tensor, labels: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        """Per-row loss, shape (..., B)."""
        ...


class Keyed:
    """A loss with a stable ``key``: text naming what it computes, the same in every process (a
    fit's cache key includes it, ``alice_il.algorithms.fit_cache``; a loss without one is not cached)."""

    def __init__(self, fn: Loss, key: str) -> None:
        self.fn, self.key = fn, key

    def __call__(self, out: torch.Tensor, labels: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        return self.fn(out, labels, w)


def base(pcfg: PolicyConfig, space: Space) -> Loss:
    """ℓ_cs: the learner's base imitation loss for its head (weights are ignored)."""
    cfg = pcfg.resolved(space)

    def loss(out: torch.Tensor, labels: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        return imitation_loss(out, labels, cfg, space)

    bounds = [None if b is None else np.asarray(b, dtype=np.float64).tolist() for b in (space.low, space.high)]
    return Keyed(loss, "base" + json.dumps([asdict(cfg), list(space.obs_shape), space.discrete, space.n_actions, bounds]))


def cov(inner: Loss) -> Loss:
    """ALICE-Cov (Loss 1): ``w · inner`` with ``w`` the density-ratio weight of each expert row.

    With ``w is None`` (no ratio yet, e.g. the BC start) it is ``inner`` unchanged, so
    ``cov(base)`` with all-ones weights is exactly BC.
    """

    def loss(out: torch.Tensor, labels: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        lv = inner(out, labels, w)
        return lv if w is None else lv * w

    key = getattr(inner, "key", None)
    return loss if key is None else Keyed(loss, f"cov({key})")
