"""IQ-Learn (Garg et al. 2021, *IQ-Learn: Inverse soft-Q Learning for Imitation*): one soft
Q-function Q(s, a) is fitted to the demonstrations by the inverse soft-Q objective; its reward is
implicit (r = Q(s, a) − γ V(s')) and its policy is the soft-greedy policy of Q.

    Q ← MLP (the run's hidden sizes) on the learner's view; continuous actions: π ← tanh-Gaussian actor
    repeat ``updates`` times:
        (online: step the env with the current stochastic policy, ``online_steps`` in all)
        y = (1 − done) γ V(s'),  r = Q(s, a) − y
        loss = −E_expert[r] + E_ρ[V(s) − y] + 1/(4 ``chi_alpha``) E_expert[r²]
            ρ = the expert's transitions (offline) or the expert's and the agent's (online)
            V(s') from a Polyak target critic, or from the critic itself (``target``)
        continuous: π ← a step on E[α log π(ã|s) − Q(s, ã)], ã ~ π(·|s) (SAC's actor loss)
        target critic (if any) ← Polyak average (``target_tau``)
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

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.envs import Space
from alice_il.learner_config import PolicyConfig, features
from alice_il.types import check_choice, check_range, flatten

if TYPE_CHECKING:
    import torch

    from alice_il.algorithms.iq_learn_nets import Agent

# The objective and the networks (iq_learn_nets.py, torch) are imported where they are used: this
# module and its config import without torch, so the command line checks a run's params before torch.


TARGETS = ("auto", "polyak", "critic")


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
    """χ² regulariser weight: the loss adds 1/(4 · chi_alpha) · E[r²] over the expert's transitions."""
    target_tau: float = 0.005
    """Polyak rate of the target critic that gives V(s') when ``target`` uses one (1: a copy of the critic's last weights)."""
    target: str = "auto"
    """What gives V(s'): "polyak" (the target critic), "critic" (the critic itself, through its gradient), "auto" ("critic" for discrete actions online, "polyak" otherwise)."""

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
        check_choice("target", self.target, TARGETS)

    def uses_target(self, discrete: bool) -> bool:
        """Whether V(s') comes from the Polyak target critic ("auto": not for discrete actions online)."""
        if self.target == "auto":
            return not (discrete and self.online_steps > 0)
        return self.target == "polyak"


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
        from alice_il.algorithms.gail_nets import view_env

        self.env = view_env(task, pcfg, mean, std)
        self.base, self.episodes, self.n = streams.reset_seed(seed, "iq-learn", 0), 0, 0
        self.space = task.space
        dim = mean.shape[0]
        a_shape = () if task.space.discrete else (task.space.n_actions,)
        self.buf = {"obs": np.zeros((size, dim), np.float32), "act": np.zeros((size, *a_shape), np.float32),
                    "next_obs": np.zeros((size, dim), np.float32), "done": np.zeros(size, np.float32)}
        self.obs, _ = self.env.reset(seed=self.base)
        self.returns: list[float] = []

    def collect(self, agent: Agent, until: int, rng: np.random.Generator) -> None:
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
    import torch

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
    from alice_il.algorithms.iq_learn_nets import Agent, as_policy

    t0 = time.perf_counter()
    pcfg = task.bc.policy.resolved(task.space)
    expert, mean, std = expert_transitions(member, pcfg, task.space)
    agent = Agent(len(mean), pcfg, task.space, cfg, member.seed)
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
    return Trained(as_policy(net, pcfg, task.space, mean, std), info), rows


@algorithm("iq-learn", config=IQLearnConfig, needs={"demos"}, batched=False,
           smoke_params={"updates": 40, "batch_size": 32, "online_steps": 60})
def train(task: TrainInputs, cfg: IQLearnConfig) -> TrainResult:
    """IQ-Learn: inverse soft-Q learning from the demonstrations, offline or online (no expert queries)."""
    cfg.check()
    return member_by_member(task, lambda member: _train_member(task, member, cfg))

