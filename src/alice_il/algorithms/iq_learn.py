"""IQ-Learn (Garg et al. 2021, *IQ-Learn: Inverse soft-Q Learning for Imitation*): one soft
Q-function Q(s, a) is fitted to the demonstrations by the inverse soft-Q objective; its reward is
implicit (r = Q(s, a) − γ V(s')) and its policy is the soft-greedy policy of Q.

    Q ← MLP (the run's hidden sizes) on the learner's view; continuous actions: π ← tanh-Gaussian actor
    repeat ``updates`` times:
        (online: step the env with the current stochastic policy, ``online_steps`` in all)
        y = (1 − done) γ V(s'),  r = Q(s, a) − y
        loss = −E_expert[r] + E_ρ[V(s) − y] + 1/(4 ``chi_alpha``) E_ρ[r²]
            ρ = the expert's transitions (offline) or the expert's and the agent's (online)
        continuous: π ← a step on E[α log π(ã|s) − Q(s, ã)], ã ~ π(·|s) (SAC's actor loss)
        target network ← Polyak average (``target_tau``)
    return the greedy policy: argmax_a Q (discrete) or π's mean (continuous)

V is the soft value: α log Σ_a exp(Q(s, a)/α) (discrete) or Q(s, ã) − α log π(ã|s) with one
ã ~ π (continuous), α = ``temperature``. Offline (``online_steps = 0``, the default) it reads the
demonstrations only: no env steps, no expert queries. The view is GAIL's (hidden indices
dropped, the previous ``history`` actions appended, standardised by the demonstrations' feature
mean and std). Members train one after the other, each seeded from the ``iq-learn`` stream
(initialisation, minibatches, action samples, env resets), so a member's row does not depend on
the others.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.algorithms.gail import _view_env
from alice_il.envs import Space
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig, features
from alice_il.types import check_range, flatten

LOG_STD = (-5.0, 2.0)


@dataclass(frozen=True)
class IQLearnConfig:
    """IQ-Learn settings (the critic's, the actor's and the online budget)."""

    updates: int = 10_000
    """Gradient steps per member (one critic step, and one actor step for continuous actions, each)."""
    online_steps: int = 0
    """Env steps of the agent per member (0: offline, from the demonstrations alone), spread evenly over the updates."""
    batch_size: int = 256
    """Expert transitions per minibatch (online: as many agent transitions besides)."""
    lr: float = 3e-4
    """The critic's Adam learning rate."""
    actor_lr: float = 3e-5
    """The actor's Adam learning rate (continuous actions; a tenth of the critic's, as in the authors' MuJoCo runs)."""
    gamma: float = 0.99
    """Discount factor."""
    temperature: float = 0.01
    """Entropy temperature α of the soft value and of the policy."""
    chi_alpha: float = 0.5
    """χ² regulariser weight: the loss adds 1/(4 · chi_alpha) · E[r²]."""
    target_tau: float = 0.005
    """Polyak rate of the target critic that gives V(s') (1: a copy of the critic's last weights)."""

    def check(self) -> None:
        check_range("updates", self.updates, 1, 10**8, integer=True)
        check_range("online_steps", self.online_steps, 0, 10**9, integer=True)
        check_range("batch_size", self.batch_size, 1, 10**6, integer=True)
        check_range("lr", self.lr, 0, 1, lo_open=True)
        check_range("actor_lr", self.actor_lr, 0, 1, lo_open=True)
        check_range("gamma", self.gamma, 0, 1, hi_open=True)
        check_range("temperature", self.temperature, 0, 100, lo_open=True)
        check_range("chi_alpha", self.chi_alpha, 0, 10**6, lo_open=True)
        check_range("target_tau", self.target_tau, 0, 1, lo_open=True)


# --- the objective ---------------------------------------------------------------------------------


def soft_value(q: torch.Tensor, temperature: float) -> torch.Tensor:
    """V(s) = α log Σ_a exp(Q(s, a) / α) of discrete Q-values (n, A) -> (n,)."""
    return temperature * torch.logsumexp(q / temperature, dim=-1)


def iq_loss(q: torch.Tensor, v: torch.Tensor, next_v: torch.Tensor, done: torch.Tensor, is_expert: torch.Tensor,
            gamma: float, chi_alpha: float) -> tuple[torch.Tensor, dict[str, float]]:
    """The inverse soft-Q loss with the χ² regulariser on rows ρ (all rows given; ``is_expert`` marks
    the expert's): −E_expert[Q − y] + E_ρ[V − y] + 1/(4 chi_alpha) E_ρ[(Q − y)²], y = (1 − done) γ V(s')."""
    y = (1 - done) * gamma * next_v
    r = q - y
    expert_term = -r[is_expert].mean()
    value_term = (v - y).mean()
    chi2 = (r**2).mean() / (4 * chi_alpha)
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


def _as_policy(net: torch.nn.Sequential, pcfg: PolicyConfig, space: Space, mean: np.ndarray,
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


class _Agent:
    """The critic (and, for continuous actions, the actor) of one member, with its optimisers."""

    def __init__(self, in_dim: int, pcfg: PolicyConfig, space: Space, cfg: IQLearnConfig, seed: int) -> None:
        self.space, self.cfg, self.discrete = space, cfg, space.discrete
        n, hidden = space.n_actions, list(pcfg.hidden)
        with torch.random.fork_rng():
            torch.manual_seed(streams.torch_seed(seed, "iq-learn", 1))
            self.q = _mlp([in_dim, *hidden, n] if self.discrete else [in_dim + n, *hidden, 1], pcfg.activation)
            self.actor = None if self.discrete else _mlp([in_dim, *hidden, 2 * n], pcfg.activation)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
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
        with torch.no_grad():
            for p, pt in zip(self.q.parameters(), self.q_target.parameters()):
                pt.mul_(1 - cfg.target_tau).add_(p, alpha=cfg.target_tau)
        return info


# --- data -------------------------------------------------------------------------------------------


def unit_actions(acts: np.ndarray, space: Space) -> np.ndarray:
    """Env actions -> the critic's action input: indices (discrete) or [−1, 1] (continuous, clipped
    inside the open interval so the tanh actor can reach it)."""
    if space.discrete:
        return np.asarray(acts).reshape(-1).astype(np.float32)
    assert space.low is not None and space.high is not None
    a = (np.asarray(acts).reshape(-1, space.n_actions) - (space.high + space.low) / 2) / ((space.high - space.low) / 2)
    return np.clip(a, -0.999, 0.999).astype(np.float32)


def expert_transitions(member: Member, pcfg: PolicyConfig, space: Space) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The member's demonstrations as standardised view transitions (obs, act = the expert's label,
    next_obs, done = terminated at the last step), and the view's mean and std."""
    tx = flatten(member.demos, history=pcfg.history)
    x = features(tx.obs, tx.prev_acts, pcfg, space)
    k = pcfg.history
    next_prev = np.concatenate([tx.acts.reshape(len(tx), 1, *tx.acts.shape[1:]), tx.prev_acts[:, : k - 1]], axis=1)[:, :k]
    xn = features(tx.next_obs, next_prev, pcfg, space)
    mean, std = x.mean(0).astype(np.float32), np.where(x.std(0) < 1e-6, 1.0, x.std(0)).astype(np.float32)
    last = np.r_[tx.traj[1:] != tx.traj[:-1], True]
    done = np.array([last[i] and member.demos[tx.traj[i]].terminated for i in range(len(tx))], dtype=np.float32)
    data = {"obs": (x - mean) / std, "act": unit_actions(tx.labels, space), "next_obs": (xn - mean) / std, "done": done}
    return {k_: v.astype(np.float32) for k_, v in data.items()}, mean, std


class _Collector:
    """The agent's replay buffer, filled by stepping the learner's view of the env (GAIL's)."""

    def __init__(self, task: TrainInputs, pcfg: PolicyConfig, mean: np.ndarray, std: np.ndarray, size: int,
                 seed: int) -> None:
        self.env = _view_env(task, pcfg, mean, std)
        self.base, self.episodes, self.n = streams.reset_seed(seed, "iq-learn", 0), 0, 0
        self.space = task.space
        dim = mean.shape[0]
        a_shape = () if task.space.discrete else (task.space.n_actions,)
        self.buf = {"obs": np.zeros((size, dim), np.float32), "act": np.zeros((size, *a_shape), np.float32),
                    "next_obs": np.zeros((size, dim), np.float32), "done": np.zeros(size, np.float32)}
        self.obs, _ = self.env.reset(seed=self.base)
        self.returns: list[float] = []

    def collect(self, agent: _Agent, until: int, rng: np.random.Generator) -> None:
        while self.n < until:
            a = agent.act(self.obs, rng)
            nxt, _, term, trunc, info = self.env.step(a if not self.space.discrete else int(a))
            i = self.n
            self.buf["obs"][i], self.buf["next_obs"][i], self.buf["done"][i] = self.obs, nxt, float(term)
            self.buf["act"][i] = unit_actions(np.asarray(a)[None], self.space)[0]
            self.n += 1
            self.obs = nxt
            if term or trunc:
                self.returns.append(float(info["episode"]["r"]))
                self.episodes += 1
                self.obs, _ = self.env.reset(seed=self.base + self.episodes)

    def close(self) -> None:
        self.env.close()


def _minibatch(expert: dict[str, np.ndarray], agent: _Collector | None, rng: np.random.Generator,
               size: int) -> dict[str, torch.Tensor]:
    ie = rng.integers(len(expert["obs"]), size=size)
    parts = [{k: v[ie] for k, v in expert.items()}]
    if agent is not None:
        ia = rng.integers(agent.n, size=size)
        parts.append({k: v[ia] for k, v in agent.buf.items()})
    b = {k: torch.from_numpy(np.concatenate([p[k] for p in parts])) for k in parts[0]}
    b["is_expert"] = torch.arange(len(b["obs"])) < size
    return b


# --- training ----------------------------------------------------------------------------------------


def _train_member(task: TrainInputs, member: Member, cfg: IQLearnConfig) -> tuple[Trained, list[dict[str, Any]]]:
    """IQ-Learn for one member: its demonstrations, its seeds; returns its policy and history."""
    t0 = time.perf_counter()
    pcfg = task.bc.policy.resolved(task.space)
    expert, mean, std = expert_transitions(member, pcfg, task.space)
    agent = _Agent(len(mean), pcfg, task.space, cfg, member.seed)
    rng = streams.rng(member.seed, "iq-learn", 3)
    online = _Collector(task, pcfg, mean, std, cfg.online_steps, member.seed) if cfg.online_steps else None
    warm = min(cfg.batch_size, cfg.online_steps)
    log_every = max(1, cfg.updates // 20)
    rows: list[dict[str, Any]] = []
    for k in range(cfg.updates):
        if online is not None:
            online.collect(agent, warm + (k + 1) * (cfg.online_steps - warm) // cfg.updates if k else warm, rng)
        losses = agent.update(_minibatch(expert, online, rng, cfg.batch_size))
        if (k + 1) % log_every == 0 or k + 1 == cfg.updates:
            rows.append({"step": k + 1, "seed": member.seed, **losses,
                         "time/env_steps": online.n if online is not None else 0})
    if online is not None:
        online.collect(agent, cfg.online_steps, rng)
        online.close()
    net = agent.q if agent.actor is None else agent.actor
    info: dict[str, Any] = {"env_steps": online.n if online is not None else 0, "iq_wall_s": time.perf_counter() - t0,
            "iq_updates": cfg.updates, "iq_mode": "online" if online is not None else "offline",
            "iq_expert_reward": rows[-1]["charts/expert_reward"],
            "iq_train_env_return": float(np.mean(online.returns[-100:])) if online and online.returns else None}
    return Trained(_as_policy(net, pcfg, task.space, mean, std), info), rows


@algorithm("iq-learn", config=IQLearnConfig, needs={"demos"}, batched=False,
           smoke_params={"updates": 40, "batch_size": 32, "online_steps": 60})
def train(task: TrainInputs, cfg: IQLearnConfig) -> TrainResult:
    """IQ-Learn: inverse soft-Q learning from the demonstrations, offline or online (no expert queries)."""
    cfg.check()
    return member_by_member(task, lambda member: _train_member(task, member, cfg))

