"""SQIL's torch and Stable-Baselines3 machinery: the replay buffer that mixes demonstration
transitions into every minibatch, the soft Bellman loss, the soft-Q DQN and the logging callback
(``sqil.py`` holds the algorithm and imports this module when it trains, so that its params are
checked without torch).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import ReplayBufferSamples

if TYPE_CHECKING:
    from alice_il.algorithms.sqil import DemoTransitions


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


class Log(BaseCallback):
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
