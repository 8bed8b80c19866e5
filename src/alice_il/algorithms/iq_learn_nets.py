"""IQ-Learn's torch half: the inverse soft-Q objective, the critic and actor networks with their
updates (``Agent``) and the trained network as a ``LearnerPolicy`` (``iq_learn.py`` holds the
algorithm and imports this module when it trains, so that its params are checked without torch).
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.envs import Space
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig

if TYPE_CHECKING:
    from alice_il.algorithms.iq_learn import IQLearnConfig

LOG_STD = (-5.0, 2.0)


# --- the objective ---------------------------------------------------------------------------------


def soft_value(q: torch.Tensor, temperature: float) -> torch.Tensor:
    """V(s) = α log Σ_a exp(Q(s, a) / α) of discrete Q-values (n, A) -> (n,)."""
    return temperature * torch.logsumexp(q / temperature, dim=-1)


def iq_loss(q: torch.Tensor, v: torch.Tensor, next_v: torch.Tensor, done: torch.Tensor, is_expert: torch.Tensor,
            gamma: float, chi_alpha: float) -> tuple[torch.Tensor, dict[str, float]]:
    """The inverse soft-Q loss on rows ρ (all rows given; ``is_expert`` marks the expert's) with the χ²
    regulariser on the expert's rows: −E_expert[Q − y] + E_ρ[V − y] + 1/(4 chi_alpha) E_expert[(Q − y)²],
    y = (1 − done) γ V(s')."""
    y = (1 - done) * gamma * next_v
    r = q - y
    expert_term = -r[is_expert].mean()
    value_term = (v - y).mean()
    chi2 = (r[is_expert] ** 2).mean() / (4 * chi_alpha)
    loss = expert_term + value_term + chi2
    return loss, {"losses/iq": float(loss.detach()), "losses/value": float(value_term.detach()),
                  "losses/chi2": float(chi2.detach()), "charts/expert_reward": float(r[is_expert].mean().detach())}


# --- networks and the returned policy --------------------------------------------------------------


def _mlp(sizes: list[int], activation: str) -> torch.nn.Sequential:
    act = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[activation]
    layers: list[torch.nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(torch.nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(act())
    return torch.nn.Sequential(*layers)


def as_policy(net: torch.nn.Sequential, pcfg: PolicyConfig, space: Space, mean: np.ndarray,
               std: np.ndarray) -> LearnerPolicy:
    """The trained Q-network (argmax) or actor (its squashed mean) as a ``LearnerPolicy``."""
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    state = {}
    for i, lin in enumerate(linears):
        state[f"w{i}"] = lin.weight.detach().clone()[None]
        state[f"b{i}"] = lin.bias.detach().clone()[None, :, None]
    sizes = [linears[0].in_features] + [lin.out_features for lin in linears]
    head = "categorical" if space.discrete else "gaussian"
    model = EnsembleMLP.from_members([state], sizes, pcfg.activation)
    return LearnerPolicy(replace(pcfg, head=head), space, mean, std, model, {"algo": "iq-learn"})


class Agent:
    """The critic (and, for continuous actions, the actor) of one member, with its optimisers."""

    def __init__(self, in_dim: int, pcfg: PolicyConfig, space: Space, cfg: IQLearnConfig, seed: int) -> None:
        self.space, self.cfg, self.discrete = space, cfg, space.discrete
        n, hidden = space.n_actions, list(pcfg.hidden)
        with torch.random.fork_rng():
            torch.manual_seed(streams.torch_seed(seed, "iq-learn", 1))
            self.q = _mlp([in_dim, *hidden, n] if self.discrete else [in_dim + n, *hidden, 1], pcfg.activation)
            self.actor = None if self.discrete else _mlp([in_dim, *hidden, 2 * n], pcfg.activation)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False) if cfg.uses_target(space.discrete) else None
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr)
        self.actor_opt = None if self.actor is None else torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.gen = torch.Generator().manual_seed(streams.torch_seed(seed, "iq-learn", 2))

    def sample(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """ã ~ π(·|x) in [−1, 1] (tanh-Gaussian, reparameterised) and log π(ã|x)."""
        assert self.actor is not None
        out = self.actor(x)
        n = self.space.n_actions
        mean, log_std = out[:, :n], out[:, n:].clamp(*LOG_STD)
        u = mean + log_std.exp() * torch.randn(mean.shape, generator=self.gen)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mean) / log_std.exp()) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        return a, logp - torch.log(1 - a**2 + 1e-6).sum(-1)

    def q_value(self, net: torch.nn.Module, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        if self.discrete:
            return net(x).gather(1, a.long().view(-1, 1))[:, 0]
        return net(torch.cat([x, a], dim=1))[:, 0]

    def value(self, net: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
        t = self.cfg.temperature
        if self.discrete:
            return soft_value(net(x), t)
        a, logp = self.sample(x)
        return net(torch.cat([x, a], dim=1))[:, 0] - t * logp

    def act(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A stochastic action for the env (online collection): softmax(Q/α) or π's sample, env scale."""
        with torch.no_grad():
            xt = torch.from_numpy(x[None].astype(np.float32))
            if self.discrete:
                p = torch.softmax(self.q(xt)[0] / self.cfg.temperature, -1).double().numpy()
                return np.asarray(rng.choice(len(p), p=p / p.sum()), dtype=np.int64)
            a = self.sample(xt)[0][0].numpy()
        lo, hi = self.space.low, self.space.high
        assert lo is not None and hi is not None
        return (lo + (a + 1) * 0.5 * (hi - lo)).astype(np.float32)

    def update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        """One critic step (and one actor step) on a minibatch ``b`` (obs, act, next_obs, done, is_expert)."""
        cfg = self.cfg
        if self.q_target is None:
            next_v = self.value(self.q, b["next_obs"])
        else:
            with torch.no_grad():
                next_v = self.value(self.q_target, b["next_obs"])
        q = self.q_value(self.q, b["obs"], b["act"])
        v = self.value(self.q, b["obs"])
        loss, info = iq_loss(q, v, next_v, b["done"], b["is_expert"], cfg.gamma, cfg.chi_alpha)
        self.q_opt.zero_grad()
        loss.backward()
        self.q_opt.step()
        if self.actor is not None and self.actor_opt is not None:
            a, logp = self.sample(b["obs"])
            actor_loss = (cfg.temperature * logp - self.q(torch.cat([b["obs"], a], dim=1))[:, 0]).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            info["losses/actor"] = float(actor_loss.detach())
        if self.q_target is not None:
            with torch.no_grad():
                for p, pt in zip(self.q.parameters(), self.q_target.parameters()):
                    pt.mul_(1 - cfg.target_tau).add_(p, alpha=cfg.target_tau)
        return info
