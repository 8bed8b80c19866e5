"""The FAIL adversary: a fixed feature map φ and closed-form MMD witnesses.

The adversary class F is the unit ball of an RKHS, approximated by random Fourier features
(Rahimi & Recht): with the RBF kernel k(x, y) = exp(−‖x − y‖² / 2σ²) on *standardised* inputs,

    φ(x) = [cos(Ωᵀx̃), sin(Ωᵀx̃)] / √(D/2),   Ω ~ N(0, σ⁻² I) with D/2 columns,  x̃ = (x − m) / s,

so φ(x)·φ(y) is an unbiased estimate of k(x, y) and φ(x)·φ(x) = 1 exactly. m and s are the
per-dimension mean and standard deviation of the expert's next states and σ is the median
pairwise distance between standardised expert next states (the median heuristic); all three are
fixed per fit. ``kind="linear"`` uses φ(x) = x̃ (first-moment matching).

For distributions P, Q with embeddings μ_P = E_P φ, μ_Q = E_Q φ the best response over the
unit ball is the witness w = (μ_P − μ_Q) / ‖μ_P − μ_Q‖, whose payoff ⟨w, μ_P − μ_Q⟩ is the MMD;
for the squared MMD the variational form ‖μ_P − μ_Q‖² = max_f 2⟨f, μ_P − μ_Q⟩ − ‖f‖² has the
unnormalised best response f = μ_P − μ_Q. Feature maps are batched over S ensemble members
(one map per member/seed): inputs (S, ..., d) -> (S, ..., D).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.policies import bmm

FEATURES = ("rff", "linear")


@dataclass
class FeatureMap:
    """S members' fixed feature maps (see the module docstring)."""

    kind: str
    mean: torch.Tensor  # (S, d)
    std: torch.Tensor  # (S, d)
    omega: torch.Tensor | None  # (S, d, D/2) frequencies, already divided by the bandwidth
    bandwidth: np.ndarray  # (S,) σ in standardised units (nan for linear)
    _proj: tuple[torch.Tensor, torch.Tensor] | None = field(default=None, repr=False)

    @property
    def dim(self) -> int:
        return int(self.mean.shape[1]) if self.omega is None else 2 * int(self.omega.shape[2])

    def __call__(self, z: torch.Tensor) -> torch.Tensor:
        """(S, ..., d) -> (S, ..., D)."""
        S, d = z.shape[0], z.shape[-1]
        mid = z.shape[1:-1]
        z = z.reshape(S, -1, d).to(torch.float32)
        if self.omega is None:
            return ((z - self.mean[:, None]) / self.std[:, None]).reshape(S, *mid, d)
        if self._proj is None:  # fold the standardisation into the projection: x̃Ω = z(Ω/s) − (m/s)Ω
            w = self.omega / self.std.unsqueeze(-1)
            self._proj = (w, -bmm((self.mean / self.std).unsqueeze(1), self.omega))
        w, b = self._proj
        p = bmm(z, w, b)
        h = p.shape[-1]
        out = torch.empty(*p.shape[:-1], 2 * h)
        torch.cos(p, out=out[..., :h])
        torch.sin(p, out=out[..., h:])
        return out.mul_(1.0 / math.sqrt(h)).reshape(S, *mid, 2 * h)


def median_heuristic(x: np.ndarray, rng: np.random.Generator, max_points: int = 1000) -> float:
    """Median pairwise Euclidean distance (distinct pairs, up to ``max_points`` sampled rows).

    Falls back to the root-mean-square pairwise distance when the median collapses (below 5% of
    it): that happens when one point holds over half the sample — e.g. a pendulum held upright
    for most of every demonstration — and a bandwidth near 0 would make the kernel a delta.
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) > max_points:
        x = x[rng.choice(len(x), max_points, replace=False)]
    if len(x) < 2:
        return 1.0
    sq = (x**2).sum(1)
    d2 = np.maximum(sq[:, None] + sq[None] - 2 * x @ x.T, 0.0)
    iu = np.triu_indices(len(x), 1)
    med = float(np.sqrt(np.median(d2[iu])))
    rms = float(np.sqrt(np.mean(d2[iu])))
    if med < 0.05 * rms:
        med = rms
    return med if med > 1e-8 else 1.0


def make_feature_map(
    expert_next: Sequence[np.ndarray],
    seeds: Sequence[int],
    *,
    kind: str = "rff",
    n_features: int = 256,
    bandwidth: float = 0.0,
    standardize: bool = True,
) -> FeatureMap:
    """One feature map per member, fitted on that member's expert next states (n_s, d).

    ``bandwidth`` > 0 fixes σ (in standardised units); 0 uses the median heuristic.
    """
    if kind not in FEATURES:
        raise ValueError(f"unknown adversary features {kind!r}; choose one of {FEATURES}")
    if kind == "rff" and (n_features < 2 or n_features % 2):
        raise ValueError(f"n_features must be an even number >= 2 (cos/sin pairs), got {n_features}")
    means, stds, omegas, bws = [], [], [], []
    for z, seed in zip(expert_next, seeds):
        z = np.asarray(z, dtype=np.float64)
        m = z.mean(0) if standardize else np.zeros(z.shape[1])
        s = z.std(0) if standardize else np.ones(z.shape[1])
        s = np.where(s < 1e-6, 1.0, s)
        rng = streams.rng(seed, "fail-features")
        means.append(m)
        stds.append(s)
        if kind == "rff":
            bw = bandwidth if bandwidth > 0 else median_heuristic((z - m) / s, rng)
            omegas.append(rng.standard_normal((z.shape[1], n_features // 2)) / bw)
            bws.append(bw)
        else:
            bws.append(float("nan"))
    f32 = lambda a: torch.from_numpy(np.stack(a).astype(np.float32))  # noqa: E731
    return FeatureMap(kind, f32(means), f32(stds), f32(omegas) if omegas else None, np.asarray(bws))


def mmd2_biased(fx: torch.Tensor, fy: torch.Tensor) -> torch.Tensor:
    """V-statistic ‖mean φ(x) − mean φ(y)‖² from features (..., n, D), (..., m, D)."""
    return ((fx.mean(-2) - fy.mean(-2)) ** 2).sum(-1)


def mmd2_unbiased(fx: torch.Tensor, fy: torch.Tensor) -> torch.Tensor:
    """U-statistic estimate of MMD² (unbiased for the feature kernel φ·φ) from (..., n, D), (..., m, D)."""
    n, m = fx.shape[-2], fy.shape[-2]
    sx, sy = fx.sum(-2), fy.sum(-2)
    kxx = ((sx**2).sum(-1) - (fx**2).sum((-1, -2))) / (n * (n - 1))
    kyy = ((sy**2).sum(-1) - (fy**2).sum((-1, -2))) / (m * (m - 1))
    kxy = (sx * sy).sum(-1) / (n * m)
    return kxx + kyy - 2 * kxy


def rbf_mmd2_gaussians(mu1: np.ndarray, cov1: np.ndarray, mu2: np.ndarray, cov2: np.ndarray, sigma: float) -> float:
    """Closed-form MMD² between N(μ1, Σ1) and N(μ2, Σ2) under k(x, y) = exp(−‖x − y‖² / 2σ²).

    E k(X, Y) for independent X ~ N(a, A), Y ~ N(b, B) is
    det(I + (A + B)/σ²)^(−1/2) · exp(−½ (a − b)ᵀ (A + B + σ² I)⁻¹ (a − b)).
    """

    def ek(a: np.ndarray, A: np.ndarray, b: np.ndarray, B: np.ndarray) -> float:
        d = len(a)
        C = A + B
        diff = a - b
        det = np.linalg.det(np.eye(d) + C / sigma**2)
        quad = diff @ np.linalg.solve(C + sigma**2 * np.eye(d), diff)
        return float(det**-0.5 * np.exp(-0.5 * quad))

    return ek(mu1, cov1, mu1, cov1) + ek(mu2, cov2, mu2, cov2) - 2 * ek(mu1, cov1, mu2, cov2)


def witness(diff: torch.Tensor, objective: str, eps: float = 1e-12) -> torch.Tensor:
    """Closed-form best response to an embedding difference μ_learner − μ_expert (..., D), detached.

    ``"mmd"``: the unit-ball witness diff / ‖diff‖ (payoff ⟨w, diff⟩ = MMD); ``"mmd2"``: diff itself
    (payoff 2⟨f, diff⟩ − ‖f‖² = MMD²). A zero difference gives a zero witness.
    """
    d = diff.detach()
    if objective == "mmd":
        return d / d.norm(dim=-1, keepdim=True).clamp_min(eps)
    if objective == "mmd2":
        return d
    raise ValueError(f"unknown objective {objective!r}; choose 'mmd2' or 'mmd'")


def payoff_scale(objective: str) -> float:
    """Factor on ⟨f, μ_learner⟩ in the learner's loss: 1 for the MMD, 2 for the MMD² variational form."""
    return 2.0 if objective == "mmd2" else 1.0
