"""The FAIL losses' training machinery: padded rows and fixed-width minibatches, the learner's
next-state embedding under the ensemble, and the Adam updates of an objective (``fit_fail``).

Batch independence: minibatches always have the configured width, every member has its own
simulator and stream, and wherever rows are padded a forward pass runs per member
(``EnsembleMLP.member_forward``), so a seed's numbers do not depend on the other members.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from alice_il.algorithms.alice.fail_loss import (
    Embedding,
    Objective,
    Rows,
    batch,
    embed,
    kernel_next,
)
from alice_il.algorithms.alice.mmd import FeatureMap
from alice_il.algorithms.alice.nextstate import Next, OneStep
from alice_il.algorithms.fit import FastAdamW
from alice_il.envs import Space
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig, decode, features, new_policies
from alice_il.policies.heads import sample

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_fail import FailSettings


def pad(arrays: Sequence[np.ndarray], dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Per-member arrays (n_s, ...) -> one (S, max n_s, ...) tensor, zero-padded."""
    n = max(len(a) for a in arrays)
    shape = arrays[0].shape[1:]
    out = np.zeros((len(arrays), max(n, 1), *shape), dtype=arrays[0].dtype)
    for s, a in enumerate(arrays):
        out[s, : len(a)] = a
    return torch.from_numpy(out).to(dtype)


def indices(n: np.ndarray, width: int, rngs: Sequence[np.random.Generator]) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-member row indices (S, B) and validity mask: all rows if a member has ≤ B, else B draws.

    B is always ``width`` (short members are padded with invalid rows), so a member's minibatch
    tensors have the same shape whatever the other members hold."""
    b = int(width)
    idx = np.zeros((len(n), b), dtype=np.int64)
    valid = np.zeros((len(n), b), dtype=np.float32)
    for s, (ns, rng) in enumerate(zip(n, rngs)):
        if ns <= b:
            idx[s, :ns] = np.arange(ns)
            valid[s, :ns] = 1
        else:
            idx[s] = rng.integers(ns, size=b)
            valid[s] = 1
    return torch.from_numpy(idx), torch.from_numpy(valid)


def member_features(obs: np.ndarray, prev: np.ndarray, pcfg: PolicyConfig, space: Space, p: LearnerPolicy) -> np.ndarray:
    """Policy inputs normalised by the member's BC start."""
    return ((features(obs, prev, pcfg, space) - p.mean) / p.std).astype(np.float32)


def next_features(nx: Next, prev: np.ndarray, pcfg: PolicyConfig, space: Space,
                  p: LearnerPolicy) -> tuple[np.ndarray, np.ndarray]:
    """Discrete, the state–action adversary: the policy's inputs at every action's next observation
    (n, A, F), normalised by the member's BC start (``prev`` (n, k): the previous actions at s; at
    s'_a they are a followed by the k − 1 newest of them), and (n, A) 1 where s'_a did not terminate."""
    n, A = nx.terminated.shape
    acts = np.broadcast_to(np.arange(A, dtype=np.int64)[None, :, None], (n, A, 1))
    prev_next = np.concatenate([acts, np.broadcast_to(prev[:, None, : max(pcfg.history - 1, 0)],
                                                      (n, A, max(pcfg.history - 1, 0)))], axis=2)[..., : pcfg.history]
    obs = nx.obs.reshape(n * A, *nx.obs.shape[2:])
    x = member_features(obs, prev_next.reshape(n * A, pcfg.history), pcfg, space, p)
    return x.reshape(n, A, -1), (~nx.terminated).astype(np.float32)


#: Continuous actions: K actions drawn per state for the score-function gradient.
ACTION_SAMPLES = 8


def sample_actions(model: EnsembleMLP, rows: Rows, states: Sequence[np.ndarray], sims: Sequence[OneStep],
                   rngs: Sequence[np.random.Generator], pcfg: PolicyConfig, space: Space) -> Rows:
    """Continuous actions: draw ``ACTION_SAMPLES`` actions per row from the current policy and step
    the simulator."""
    zs, acts, logps = [], [], []
    for s, (st, rng) in enumerate(zip(states, rngs)):
        n = int(rows.n[s])
        with torch.no_grad():
            mean, log_std = decode(model.member_forward(s, rows.x[s, :n]), pcfg, space)
        assert log_std is not None
        a, lp = sample(mean.numpy(), log_std.numpy(), space, rng, ACTION_SAMPLES)
        nx = sims[s].step(st, np.clip(a, space.low, space.high))
        zs.append(kernel_next(nx))
        acts.append(a)
        logps.append(lp)
    return rows._replace(z=pad(zs), acts=pad(acts), logp_old=pad(logps))


def model_embed(model: EnsembleMLP, b: Rows, fmap: FeatureMap, pcfg: PolicyConfig, space: Space) -> Embedding:
    """The learner's embedding of minibatch ``b`` under ``model`` (with the state–action adversary's
    rows, ``b.xn``: also the policy at every action's next observation)."""
    out_next = None
    if b.xn is not None:
        S, B, A, F = b.xn.shape
        out_next = model(b.xn.reshape(S, B * A, F)).reshape(S, B, A, -1)
    return embed(model(b.x), b, fmap, pcfg, space, out_next)


def fit_fail(model: EnsembleMLP, rows: Rows, objective: Objective, cfg: FailSettings, steps: int, pcfg: PolicyConfig,
             space: Space, rngs: Sequence[np.random.Generator]) -> tuple[np.ndarray, np.ndarray]:
    """``steps`` Adam updates of ``objective`` on ``rows``; returns the per-member mean loss and
    divergence estimate over the last quarter of the updates."""
    S = len(rows.n)
    opt = FastAdamW(list(model.parameters()), cfg.learning_rate(space), 0.0)  # Adam: AdamW without weight decay
    tail = max(1, steps // 4)
    loss_acc, div_acc = np.zeros(S), np.zeros(S)
    n_acc = 0
    last = (np.zeros(S), np.zeros(S))
    for step in range(steps):
        idx, valid = indices(rows.n, cfg.batch_size, rngs)
        b = batch(rows, idx)
        e = model_embed(model, b, objective.fmap, pcfg, space)
        loss, div = objective.minibatch(e, b, valid)
        opt.zero_grad()
        loss.sum().backward()
        opt.step()
        last = (loss.detach().numpy(), div.detach().numpy())
        if step >= steps - tail:
            loss_acc += last[0]
            div_acc += last[1]
            n_acc += 1
    if n_acc == 0:  # no update (steps = 0)
        return last
    return loss_acc / n_acc, div_acc / n_acc


def refit(model: EnsembleMLP, rows: Rows, states: Sequence[np.ndarray], sims: Sequence[OneStep],
          rngs: Sequence[np.random.Generator], objective: Objective, cfg: FailSettings, pcfg: PolicyConfig,
          space: Space) -> tuple[np.ndarray, np.ndarray]:
    """One refit on the iterative schedule: ``cfg.steps`` updates of ``objective`` on ``rows``
    (continuous: the actions of every row drawn from ``states[m]`` first); returns the per-member
    loss and divergence."""
    if not space.discrete:
        rows = sample_actions(model, rows, states, sims, rngs, pcfg, space)
    return fit_fail(model, rows, objective, cfg, cfg.steps, pcfg, space, rngs)


def ensemble(policies: Sequence[LearnerPolicy]) -> EnsembleMLP:
    """The members' policies as one trainable ensemble."""
    p0 = policies[0]
    return EnsembleMLP.from_members([p.model.member_state(0) for p in policies], p0.model.sizes, p0.cfg.activation)


def snapshot(model: EnsembleMLP, pcfg: PolicyConfig, space: Space, start: Sequence[LearnerPolicy]) -> list[LearnerPolicy]:
    """The ensemble's current weights as one policy per member (with its BC start's normalisation)."""
    return new_policies(pcfg, space, np.stack([p.mean for p in start]), np.stack([p.std for p in start]), model)
