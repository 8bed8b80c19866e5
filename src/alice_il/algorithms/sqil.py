"""SQIL (Reddy, Dragan & Levine 2019): soft Q-learning on a replay buffer whose samples are half
demonstration transitions with reward 1 and half the agent's own transitions with reward 0.

    buffer ← empty (the agent's transitions); demos ← every (view, expert label, next view, done)
        of the seed's demonstrations
    repeat until ``timesteps`` env steps:
        act in the env (random before ``learning_starts``, then the soft-Q policy), store the
        transition (the env's reward is replaced by 0)
        every ``train_freq`` steps, ``gradient_steps`` updates on a minibatch of ``batch_size``:
            ``batch_size // 2`` demo transitions (r = 1) + the rest from the buffer (r = 0)
            discrete: Q ← squared soft Bellman error, target r + γ (1 − d) α log Σ_a' exp(Q̄(s', a') / α)
            continuous: SAC's critic, actor and temperature updates on the same minibatch
        Q̄ ← Polyak average of Q with rate ``tau``
    return the greedy policy (argmax Q; SAC's mean action)

Discrete actions use a small subclass of Stable-Baselines3's DQN (its loss replaced by the soft
Bellman error, its ε-greedy exploration by Boltzmann sampling from exp(Q / α)); continuous ones
Stable-Baselines3's SAC. Both read the mixed minibatches from ``DemoMixBuffer``.

No expert queries: only the run's demonstrations and the simulator. The Q-network (and SAC's
actor) sees the run's observation view, as GAIL's PPO does (the same env wrapper and policy
type). Members train one after the other, each seeded from the ``sqil`` stream, so a member's
row does not depend on the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3 import DQN, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import DummyVecEnv

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.algorithms.gail import GailPolicy, _view_env, demo_view
from alice_il.envs import Space
from alice_il.policies import PolicyConfig, features
from alice_il.types import Trajectory, check_range, previous_actions


@dataclass(frozen=True)
class SqilConfig:
    """SQIL settings (the off-policy learner's)."""

    timesteps: int = 100_000
    """Env steps per member (the RL budget)."""
    buffer_size: int = 100_000
    """Capacity of the agent's replay buffer (transitions; the demonstrations are kept apart)."""
    learning_starts: int = 1_000
    """Env steps of uniformly random actions before the first update."""
    batch_size: int = 256
    """Minibatch size: half demonstration transitions (r = 1), half the agent's (r = 0)."""
    learning_rate: float = 3e-4
    """Adam learning rate (Q-network; SAC: actor, critics and temperature)."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target network(s): after every env step (discrete) or every update (SAC)."""
    train_freq: int = 1
    """Env steps between update phases."""
    gradient_steps: int = 1
    """Updates per update phase."""
    alpha: float = 0.01
    """Temperature α. Discrete: the soft Bellman target's α·logsumexp(Q/α) and Boltzmann exploration
    ∝ exp(Q/α). Continuous: SAC's entropy coefficient (its initial value if ``auto_alpha``)."""
    auto_alpha: bool = True
    """Continuous only: SAC tunes α towards the target entropy −dim(A)."""

    def check(self) -> None:
        check_range("timesteps", self.timesteps, 1, 10**9, integer=True)
        check_range("buffer_size", self.buffer_size, 1, 10**8, integer=True)
        check_range("learning_starts", self.learning_starts, 0, 10**9, integer=True)
        check_range("batch_size", self.batch_size, 2, 10**6, integer=True)
        check_range("learning_rate", self.learning_rate, 0, 1, lo_open=True)
        check_range("gamma", self.gamma, 0, 1, hi_open=True)
        check_range("tau", self.tau, 0, 1, lo_open=True)
        check_range("train_freq", self.train_freq, 1, 10**6, integer=True)
        check_range("gradient_steps", self.gradient_steps, 1, 10**6, integer=True)
        check_range("alpha", self.alpha, 0, 100, lo_open=True)


@dataclass(frozen=True)
class DemoTransitions:
    """The demonstrations as SQIL's replay rows, on the standardised view (actions as the buffer stores them)."""

    obs: np.ndarray
    acts: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray


def demo_transitions(demos: list[Trajectory], pcfg: PolicyConfig, space: Space, mean: np.ndarray,
                     std: np.ndarray) -> DemoTransitions:
    """Every demonstration step as (view, expert label, next view, done): the next view's previous
    actions are the executed ones (what the env wrapper shows), done only at a true termination;
    continuous labels scaled to [−1, 1] by the action bounds (as SAC's buffer stores actions)."""
    obs, acts, nxt, dones = [], [], [], []
    for tr in demos:
        t = len(tr)
        prev = previous_actions(np.concatenate([tr.acts, tr.acts[-1:]]), pcfg.history)  # rows 0..T
        x = (features(tr.obs, prev, pcfg, space) - mean) / std
        obs.append(x[:-1])
        nxt.append(x[1:])
        acts.append(tr.labels.reshape(t, -1))
        dones.append(np.r_[np.zeros(t - 1), float(tr.terminated)])
    a = np.concatenate(acts)
    if not space.discrete:
        assert space.low is not None and space.high is not None
        a = np.clip(2 * (a - space.low) / (space.high - space.low) - 1, -1, 1).astype(np.float32)
    return DemoTransitions(np.concatenate(obs).astype(np.float32), a, np.concatenate(nxt).astype(np.float32),
                           np.concatenate(dones).astype(np.float32))


class DemoMixBuffer(ReplayBuffer):
    """SB3's replay buffer of the agent's transitions whose every sample is ``batch_size // 2``
    demonstration transitions with reward 1 followed by the rest from the agent with reward 0.
    Demonstration rows are drawn with NumPy's global generator, as SB3 draws its own (seeded by
    the model's seed)."""

    def __init__(self, *args: Any, demo: DemoTransitions, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.demo = demo

    def sample(self, batch_size: int, env: Any = None) -> ReplayBufferSamples:
        n_demo = batch_size // 2
        agent = super().sample(batch_size - n_demo, env=env)
        i = np.random.randint(0, len(self.demo.obs), size=n_demo)
        d = self.demo
        demo = [self.to_torch(a) for a in (d.obs[i], d.acts[i].astype(self.actions.dtype), d.next_obs[i],
                                           d.dones[i].reshape(-1, 1))]
        ones = torch.ones((n_demo, 1), dtype=agent.rewards.dtype)
        return ReplayBufferSamples(
            torch.cat([demo[0], agent.observations]), torch.cat([demo[1], agent.actions]),
            torch.cat([demo[2], agent.next_observations]), torch.cat([demo[3], agent.dones]),
            torch.cat([ones, torch.zeros_like(agent.rewards)]))


def soft_value(q: torch.Tensor, alpha: float) -> torch.Tensor:
    """V(s) = α log Σ_a exp(Q(s, a) / α), the soft maximum over the last axis."""
    return alpha * torch.logsumexp(q / alpha, dim=-1)


def soft_bellman_loss(q: torch.Tensor, acts: torch.Tensor, rewards: torch.Tensor, dones: torch.Tensor,
                      next_q_target: torch.Tensor, gamma: float, alpha: float) -> torch.Tensor:
    """Mean squared soft Bellman error of Q(s, a) (q: (B, A), acts: (B, 1) int, the rest (B, 1) / (B, A))."""
    target = rewards + gamma * (1 - dones) * soft_value(next_q_target, alpha).reshape(-1, 1)
    return torch.nn.functional.mse_loss(torch.gather(q, 1, acts.long()), target.detach())


class SoftDQN(DQN):
    """SB3's DQN with the soft Bellman target and Boltzmann exploration (soft Q-learning)."""

    def __init__(self, *args: Any, alpha: float, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.alpha = alpha
        self.last_loss = float("nan")

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size)  # type: ignore[union-attr]
            with torch.no_grad():
                next_q = self.q_net_target(data.next_observations)
            loss = soft_bellman_loss(self.q_net(data.observations), data.actions, data.rewards, data.dones,
                                     next_q, self.gamma, self.alpha)
            self.policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self.last_loss = float(loss.detach())
        self._n_updates += gradient_steps

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[np.ndarray, Any]:
        if deterministic:
            return self.policy.predict(observation, state, episode_start, True)
        obs, _ = self.policy.obs_to_tensor(observation)
        with torch.no_grad():
            p = torch.softmax(self.q_net(obs) / self.alpha, dim=-1).double().numpy()
        u = np.random.random_sample((len(p), 1))  # NumPy's global generator, seeded by SB3
        acts = np.minimum((np.cumsum(p / p.sum(1, keepdims=True), axis=1) < u).sum(1), p.shape[1] - 1)
        return acts.astype(np.int64), state


class _Log(BaseCallback):
    """A history row every ``every`` env steps: the mean env return of the last ≤ 100 training
    episodes (true reward, from the Monitor) and the last loss."""

    def __init__(self, every: int, seed: int, rows: list[dict[str, Any]]) -> None:
        super().__init__()
        self.every, self.seed, self.rows = every, seed, rows

    def env_return(self) -> float:
        ret = [ep["r"] for ep in self.model.ep_info_buffer or []]
        return float(np.mean(ret)) if ret else float("nan")

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            log = self.model.logger.name_to_value
            loss = getattr(self.model, "last_loss", log.get("train/critic_loss", float("nan")))
            self.rows.append({"step": int(self.num_timesteps), "seed": self.seed, "time/env_steps": int(self.num_timesteps),
                              "charts/env_return": self.env_return(), "losses/td": float(loss)})
        return True


def _model(task: TrainInputs, member: Member, cfg: SqilConfig, venv: DummyVecEnv, demo: DemoTransitions,
           hidden: list[int]) -> DQN | SAC:
    """The off-policy learner of one member: SoftDQN (discrete) or SAC (continuous), on the mixed buffer."""
    common: dict[str, Any] = dict(
        learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size, learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps, replay_buffer_class=DemoMixBuffer, replay_buffer_kwargs={"demo": demo},
        seed=streams.reset_seed(member.seed, "sqil", 0), device="cpu", verbose=0)
    if task.space.discrete:
        return SoftDQN("MlpPolicy", venv, alpha=cfg.alpha, target_update_interval=1, exploration_initial_eps=0.0,
                       exploration_final_eps=0.0, policy_kwargs={"net_arch": hidden}, **common)
    ent = f"auto_{cfg.alpha}" if cfg.auto_alpha else cfg.alpha
    return SAC("MlpPolicy", venv, ent_coef=ent, policy_kwargs={"net_arch": hidden}, **common)


def _train_member(task: TrainInputs, member: Member, cfg: SqilConfig) -> tuple[Trained, list[dict[str, Any]]]:
    """SQIL for one member: its demonstrations, its seeds; returns its policy and history."""
    t0 = time.perf_counter()
    pcfg, tx, x, mean, std = demo_view(task, member)
    demo = demo_transitions(member.demos, pcfg, task.space, mean, std)
    venv = DummyVecEnv([lambda: _view_env(task, pcfg, mean, std)])
    model = _model(task, member, cfg, venv, demo, list(pcfg.hidden))
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp/SB3-* folder per learn()
    rows: list[dict[str, Any]] = []
    cb = _Log(max(1, cfg.timesteps // 50), member.seed, rows)
    model.learn(total_timesteps=cfg.timesteps, callback=cb)
    venv.close()
    info = {"env_steps": int(model.num_timesteps), "sqil_wall_s": time.perf_counter() - t0,
            "sqil_updates": int(model._n_updates), "sqil_demo_transitions": len(demo.obs),
            "sqil_train_env_return": cb.env_return()}
    return Trained(GailPolicy(model.policy, pcfg, task.space, mean, std), info), rows


@algorithm("sqil", config=SqilConfig, needs={"demos"}, batched=False,
           smoke_params={"timesteps": 200, "learning_starts": 100, "batch_size": 32, "buffer_size": 1_000})
def train(task: TrainInputs, cfg: SqilConfig) -> TrainResult:
    """SQIL: soft Q-learning with reward 1 on demonstrations, 0 on the agent's transitions (no expert queries)."""
    cfg.check()
    return member_by_member(task, lambda member: _train_member(task, member, cfg))
