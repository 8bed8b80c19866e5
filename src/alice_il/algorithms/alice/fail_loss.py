"""The FAIL objectives: what the adversary sees, the learner's next-state embedding, the payoffs
and their closed-form witnesses (ALICE-FAIL's Loss 2 and ALICE-Cov-FAIL's Loss 3).

**Adversary** (``alice.mmd``): F = unit ball of an RBF-kernel RKHS via random Fourier features
(or linear features), fixed per fit (standardisation and median-heuristic bandwidth from the
expert's next states). For embeddings μ_L (learner) and μ_E (expert) the best response is
closed form; ``objective="mmd2"`` plays the variational form ‖μ_L − μ_E‖² = max_f 2⟨f, μ_L − μ_E⟩
− ‖f‖² (f = μ_L − μ_E), ``"mmd"`` the unit-ball witness w = (μ_L − μ_E)/‖μ_L − μ_E‖. The learner
minimises the payoff with f held fixed and the adversary recomputed on every minibatch, so its
gradient is exactly ∇MMD² (or ∇MMD). A never-recomputed f that is zero or constant gives zero
gradient — the authors' bug.

**Next states** (``alice.nextstate``): reset the simulator to s and step once per candidate
action. *Discrete*: every action, so the learner's embedding of state s is e(s) = Σ_a π(a|s)
φ(s'_a) and the loss is exactly differentiable in π. Next states of fixed rows are computed once
per fit (deterministic dynamics are cached), so training is pure tensor ops.
*Continuous*: K actions a_k ~ π_old(·|s) per state (π_old = the policy when they were drawn,
redrawn every iteration). With ρ_k = π_θ(a_k|s)/π_old(a_k|s)
the embedding is the self-normalised ê(s) = Σ ρ_k φ(s'_k) / Σ ρ_k and the gradient of ⟨f, ê⟩ is
the score-function (REINFORCE) estimator with the witness value as payoff,
    ∇ ≈ (1/K) Σ_k (f(s'_k) − b_k) ∇ log π_θ(a_k|s),   b_k = leave-one-out mean of f over the
other K − 1 samples, which is independent of a_k, so the estimator stays unbiased at θ = θ_old while
the baseline removes the state-level payoff that is common to all K samples. Its variance is
Var_a[f(s'_a)] ‖∇log π‖² / K per state (the baseline removes E_a[f(s'_a)]² from the second moment);
away from θ_old the ratio is PPO-clipped to [1 − c, 1 + c] (c = ``RATIO_CLIP``), which also bounds it.

**Minibatch witnesses are leave-one-out**: row i's witness uses the learner rows of its group
other than i (and the exact expert embedding of the group), so the minibatch loss is the
U-statistic — an unbiased MMD² estimate whose gradient has no O(1/B) self-term pulling the
policy towards low-variance next states. Reported ``mmd2/train`` is that estimate (it can be
slightly negative).

**Loss 2** (``Pooled``, ALICE-FAIL): one witness per time bucket, learner roll-in states at t
against the expert's states at t + 1. **Loss 3** (``PerState``, ALICE-Cov-FAIL): one witness per
expert state, the learner's next states from s* against the next state under the expert's label
a*, weighted by the density ratio r̂(s*). Both are ``Objective``s (a minibatch loss); the training loop is
``fail_fit.fit_fail``; the expert's embeddings and the on-policy score are ``fail_score``. In the composable style of ``alice.losses``, Loss 3 is ``cov`` applied to
the per-state IPM (a weight per expert row times an inner per-row loss); neither can be a
``Loss(out, labels, w)`` callable because they need the rows' next states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import torch

from alice_il.algorithms.alice.mmd import FeatureMap, payoff_scale, witness
from alice_il.algorithms.alice.nextstate import Next
from alice_il.envs import Space
from alice_il.policies import PolicyConfig, bmm
from alice_il.policies.heads import log_prob
from alice_il.types import Trajectory

# ----------------------------------------------------------------------------------------------
# what the adversary sees: kernel inputs of next states, time buckets


def kernel_next(nx: Next) -> np.ndarray:
    """Kernel inputs (n, k, dz) of one-step next states: their simulator states."""
    return nx.states.astype(np.float32)


def next_inputs(trajs: Sequence[Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """Kernel inputs of the trajectories' next states (n, dz) and the step t of each transition."""
    z = np.concatenate([tr.states[1:] for tr in trajs])  # type: ignore[index]
    t = np.concatenate([np.arange(len(tr), dtype=np.int64) for tr in trajs])
    return z.astype(np.float32), t


#: PPO clip c on the continuous actions' importance ratio π_θ / π_old.
RATIO_CLIP = 0.2

#: Iterative ALICE-FAIL's equal-width time buckets over the horizon (one MMD each), also those of
#: the on-policy MMD² every FAIL iterate is scored by.
TIME_BUCKETS = 10


def bucket(t: np.ndarray, horizon: int, n_buckets: int) -> np.ndarray:
    """Equal-width time bucket of each step t over the horizon."""
    return np.minimum(np.asarray(t, dtype=np.int64) * n_buckets // max(horizon, 1), n_buckets - 1)


# ----------------------------------------------------------------------------------------------
# the rows a loss is evaluated on


class Rows(NamedTuple):
    """Training rows of all members, padded to (S, N, ...); row j of member s is valid iff j < n[s].

    ``z`` are the kernel inputs of the rows' next states: (S, N, A, dz) for every discrete action
    or (S, N, K, dz) for K sampled continuous actions (``acts`` (S, N, K, d), ``logp_old`` (S, N, K)).
    ``g`` (S, N): time bucket (Loss 2); ``target`` (S, N, dz): next state under the expert's label
    and ``w`` (S, N): density-ratio weights (Loss 3). The state–action adversary (discrete) adds
    ``xn`` (S, N, A, F): the policy's inputs at every action's next observation, and ``live``
    (S, N, A): 1 where that next state did not terminate (a next action follows it).
    """

    x: torch.Tensor
    z: torch.Tensor
    n: np.ndarray
    g: torch.Tensor | None = None
    target: torch.Tensor | None = None
    w: torch.Tensor | None = None
    acts: torch.Tensor | None = None
    logp_old: torch.Tensor | None = None
    xn: torch.Tensor | None = None
    live: torch.Tensor | None = None


def gather(t: torch.Tensor | None, idx: torch.Tensor) -> torch.Tensor | None:
    """Per-member rows ``idx`` (S, B) of a (S, N, ...) tensor."""
    if t is None:
        return None
    return t[torch.arange(t.shape[0])[:, None], idx]


def batch(rows: Rows, idx: torch.Tensor) -> Rows:
    """The minibatch of rows ``idx`` (S, B): every tensor field gathered per member."""
    return Rows(*(gather(v, idx) if isinstance(v, torch.Tensor) else v for v in rows))  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------
# the learner's next-state embedding and the payoffs


class Embedding(NamedTuple):
    phi: torch.Tensor  # (S, B, k, D) features of the candidate next states
    emb: torch.Tensor  # (S, B, D) the learner's next-state embedding (detached); state–action: (S, B, A·D)
    probs: torch.Tensor | None  # (S, B, A) π(a|s) (discrete; differentiable)
    ratio: torch.Tensor | None  # (S, B, K) π_θ / π_old (continuous; differentiable)
    next_probs: torch.Tensor | None = None  # (S, B, A, A) π(a'|s'_a) · live (state–action; differentiable)


def pair_features(phi: torch.Tensor, a_probs: torch.Tensor) -> torch.Tensor:
    """Product-kernel features of (next state, next action): φ(s', a') = e_{a'} ⊗ φ(s'), averaged over
    a' ~ ``a_probs``: (..., D), (..., A) -> (..., A·D), block a' = a_probs[a'] φ(s'). With one-hot
    ``a_probs`` this is the feature map of k((s, a), (s̃, ã)) = k(s, s̃) · 1[a = ã]."""
    return (a_probs.unsqueeze(-1) * phi.unsqueeze(-2)).flatten(-2)


def _pair_embedding(p: torch.Tensor, q: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    """e(s) = Σ_a π(a|s) Σ_a' π(a'|s'_a) φ(s'_a, a') from p (S, B, A), q (S, B, A, A), phi (S, B, A, D),
    summed over a in a fixed order (element-wise ops only: the same numbers whatever S and B)."""
    emb = p[..., 0, None] * pair_features(phi[..., 0, :], q[..., 0, :])
    for a in range(1, p.shape[-1]):
        emb = emb + p[..., a, None] * pair_features(phi[..., a, :], q[..., a, :])
    return emb


def embed(out: torch.Tensor, b: Rows, fmap: FeatureMap, pcfg: PolicyConfig, space: Space,
          out_next: torch.Tensor | None = None) -> Embedding:
    """e(s) = Σ_a π(a|s) φ(s'_a) (discrete, exact) or the self-normalised IS estimate (continuous).

    With ``out_next`` (S, B, A, A): the policy's outputs at every action's next observation (the
    state–action adversary, discrete), e(s) = Σ_a π(a|s) Σ_a' π(a'|s'_a) φ(s'_a, a') (exact; a next
    state that terminated carries no next action)."""
    phi = fmap(b.z)
    if space.discrete:
        p = torch.softmax(out, dim=-1)
        if out_next is not None:
            assert b.live is not None
            q = torch.softmax(out_next, dim=-1) * b.live.unsqueeze(-1)
            return Embedding(phi, _pair_embedding(p.detach(), q.detach(), phi), p, None, q)
        emb = bmm(p.detach().reshape(-1, 1, p.shape[-1]), phi.reshape(-1, *phi.shape[-2:])).reshape(*p.shape[:2], -1)
        return Embedding(phi, emb, p, None)
    assert b.acts is not None and b.logp_old is not None
    ratio = torch.exp(log_prob(out, b.acts, pcfg, space) - b.logp_old)
    w = ratio.detach()
    emb = (w.unsqueeze(-1) * phi).sum(-2) / w.sum(-1, keepdim=True).clamp_min(1e-12)
    return Embedding(phi, emb, None, ratio)


def _payoff(e: Embedding, f: torch.Tensor) -> torch.Tensor:
    """(S, B) surrogate whose gradient is ∇⟨f, e(s)⟩ for fixed witnesses f (S, B, D) [or (S, B, K, D)].

    Discrete: Σ_a π(a|s) f(s'_a), exact; state–action: Σ_a π(a|s) Σ_a' π(a'|s'_a) f(s'_a, a'), exact,
    differentiable through both π(a|s) and π(a'|s'_a). Continuous: the score-function estimator below."""
    if e.next_probs is not None:
        assert e.probs is not None
        S, B, A, D = e.phi.shape
        fa = f.reshape(S * B, -1, D).transpose(1, 2)  # (SB, D, A'): block a' of f
        v = bmm(e.phi.reshape(S * B, A, D), fa).reshape(S, B, A, -1)  # f(s'_a, a')
        return (e.probs * (e.next_probs * v).sum(-1)).sum(-1)
    if e.probs is not None:
        S, B, A, D = e.phi.shape
        v = bmm(e.phi.reshape(S * B, A, D), f.reshape(S * B, D, 1)).reshape(S, B, A)  # f(s'_a)
        return (e.probs * v).sum(-1)
    return _score_function(e, f)


def loo_mean(phi: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Leave-one-out weighted mean over the sample axis: (S, B, K, D), (S, B, K) -> (S, B, K, D)."""
    tot = (w.unsqueeze(-1) * phi).sum(-2, keepdim=True)
    wt = w.sum(-1, keepdim=True)
    return (tot - w.unsqueeze(-1) * phi) / (wt - w).clamp_min(1e-12).unsqueeze(-1)


def _score_function(e: Embedding, f: torch.Tensor) -> torch.Tensor:
    """Surrogate whose gradient is the score-function estimate of ∇⟨f, e⟩ (S, B); f (S, B, D) or (S, B, K, D)."""
    assert e.ratio is not None
    w = e.ratio.detach()
    if f.dim() == 3:  # one witness per row: the LOO baseline from the K payoffs alone
        S, B, K, D = e.phi.shape
        v = bmm(e.phi.reshape(S * B, K, D), f.reshape(S * B, D, 1)).reshape(S, B, K)  # f(s'_k)
        wt, wv = w.sum(-1, keepdim=True), (w * v).sum(-1, keepdim=True)
        adv = v - (wv - w * v) / (wt - w).clamp_min(1e-12)
    else:
        adv = (f * (e.phi - loo_mean(e.phi, w))).sum(-1)  # f(s'_k) − LOO baseline
    adv = adv.detach()
    r = e.ratio
    return torch.maximum(r * adv, r.clamp(1 - RATIO_CLIP, 1 + RATIO_CLIP) * adv).mean(-1)


def pooled_payoff(
    e: Embedding, g: torch.Tensor, valid: torch.Tensor, mu_e: torch.Tensor, has_e: torch.Tensor, objective: str,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """ALICE-FAIL payoff on a minibatch: one witness per time bucket.

    ``g`` (S, B) bucket of each row, ``valid`` (S, B) row mask, ``mu_e`` (S, G, D) the expert's exact
    bucket embeddings, ``has_e`` (S, G) buckets with expert rows. The witness of row i is
    leave-one-out from the batch's other rows of its bucket. Returns (per-row payoff (S, B) — minimise its masked mean —, the rows'
    mask, the per-row unbiased MMD² terms (S, B) for logging).
    """
    emb = e.emb
    onehot = torch.nn.functional.one_hot(g, mu_e.shape[1]).to(emb.dtype)  # (S, B, G)
    mu_row = bmm(onehot, mu_e)
    ok = valid * (onehot * has_e.unsqueeze(1).to(emb.dtype)).sum(-1)
    oh = onehot * ok.unsqueeze(-1)
    sums = bmm(oh.transpose(1, 2), emb)  # (S, G, D)
    c_row = bmm(oh, oh.sum(1).unsqueeze(-1)).squeeze(-1)  # rows of the same bucket, incl. itself
    loo = (bmm(oh, sums) - emb) / (c_row - 1).clamp_min(1).unsqueeze(-1)
    ok = ok * (c_row > 1).to(emb.dtype)
    diff = loo - mu_row
    mmd2_rows = (diff * (emb - mu_row)).sum(-1) * ok
    f = witness(diff, objective)
    return _payoff(e, f) * payoff_scale(objective), ok, mmd2_rows


def per_state_payoff(e: Embedding, phi_target: torch.Tensor, objective: str) -> tuple[torch.Tensor, torch.Tensor]:
    """ALICE-Cov-FAIL's inner loss ℓ_ipm per expert state: learner next states vs the one under a*.

    ``phi_target`` (S, B, D) = φ(s'(s*, a*)). Discrete: witness f_i = e_i − φ*_i (exact). Continuous:
    leave-one-out over the K samples. Returns (per-row payoff (S, B), per-row divergence value: MMD² or MMD per state).
    """
    emb = e.emb
    value = ((emb - phi_target) ** 2).sum(-1)
    if objective == "mmd":
        value = value.sqrt()
    if e.probs is not None:
        f = witness(emb - phi_target, objective)
    else:
        assert e.ratio is not None
        f = witness(loo_mean(e.phi, e.ratio.detach()) - phi_target.unsqueeze(-2), objective)
    return _payoff(e, f) * payoff_scale(objective), value


# ----------------------------------------------------------------------------------------------
# the two objectives


class Objective(Protocol):
    """A FAIL loss on rows: the feature map and a minibatch loss."""

    @property
    def fmap(self) -> FeatureMap:
        """The adversary's features of next states."""
        ...

    def minibatch(self, e: Embedding, b: Rows, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per member (S,): the loss to minimise and the divergence estimate it reports, on minibatch
        ``b`` (``valid`` mask)."""
        ...


@dataclass(frozen=True)
class Pooled:
    """Loss 2 (ALICE-FAIL): one witness per time bucket ``rows.g``; ``mu_e`` (S, G, D) the expert's
    exact bucket embeddings, ``has_e`` (S, G) the buckets that have expert rows."""

    fmap: FeatureMap
    mu_e: torch.Tensor
    has_e: torch.Tensor
    objective: str = "mmd2"

    def minibatch(self, e: Embedding, b: Rows, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        assert b.g is not None
        pay, ok, mmd2_rows = pooled_payoff(e, b.g, valid, self.mu_e, self.has_e, self.objective)
        denom = ok.sum(1).clamp_min(1)
        return (pay * ok).sum(1) / denom, mmd2_rows.sum(1) / denom


@dataclass(frozen=True)
class PerState:
    """Loss 3 (ALICE-Cov-FAIL): one witness per expert state, against ``rows.target`` (the next state
    under the expert's label), rows weighted by ``rows.w`` (the density ratio)."""

    fmap: FeatureMap
    objective: str = "mmd"

    def minibatch(self, e: Embedding, b: Rows, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        assert b.target is not None and b.w is not None
        pay, value = per_state_payoff(e, self.fmap(b.target), self.objective)
        wv = b.w * valid
        denom = wv.sum(1).clamp_min(1e-12)
        return (pay * wv).sum(1) / denom, (value * wv).sum(1) / denom
