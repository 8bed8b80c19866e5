"""GAIL's torch and Stable-Baselines3 machinery: the discriminator, the callback that trains it
and rewrites each PPO rollout's reward, the learner's view of the env and the vectorised env
(``gail.py`` holds the algorithm: its settings, the per-member loop and ``train``, and imports
this module when it trains, so that its params are checked without torch). AIRL, SQIL, IQ-Learn
and reset-based IRL reuse the view and (AIRL, reset-based IRL) the discriminator.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from alice_il.envs import ActionHistory, ObservationMask, Space, make
from alice_il.envs.wrappers import encode_actions

if TYPE_CHECKING:
    from alice_il.algorithms.api import TrainInputs
    from alice_il.algorithms.gail import GailConfig
    from alice_il.learner_config import PolicyConfig


class Standardize(gym.ObservationWrapper):
    """(view − mean) / std with fixed statistics (the demonstrations')."""

    def __init__(self, env: gym.Env, mean: np.ndarray, std: np.ndarray) -> None:
        super().__init__(env)
        self.mean, self.std = mean, std
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, mean.shape, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:  # float32 throughout: no extra copy
        return ((np.asarray(observation, dtype=np.float32) - self.mean) / self.std).astype(np.float32, copy=False)


class NoReward(gym.RewardWrapper):
    """The env's own reward never reaches PPO (GAIL's reward is written into the rollout later)."""

    def reward(self, reward: Any) -> float:
        return 0.0


class RolloutVecEnv(DummyVecEnv):
    """SB3's ``DummyVecEnv`` without its per-step deep copies, for the view envs (one Box
    observation): the observation buffer is returned as one array copy and the infos list
    shallowly (every env returns fresh info dicts, read before the next step). The same steps,
    observations and infos as SB3's."""

    def __init__(self, env_fns: list[Callable[[], gym.Env]]) -> None:
        super().__init__(env_fns)
        assert self.keys == [None], "RolloutVecEnv takes one Box observation"

    def step_wait(self) -> Any:
        for i, env in enumerate(self.envs):
            obs, self.buf_rews[i], terminated, truncated, info = env.step(self.actions[i])
            self.buf_dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                info["terminal_observation"] = obs
                obs, self.reset_infos[i] = env.reset()
            self.buf_infos[i] = info
            self.buf_obs[None][i] = obs  # type: ignore[index]  # SB3 keys a Box space's buffer by None
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)

    def _obs_from_buf(self) -> Any:
        return self.buf_obs[None].copy()  # type: ignore[index]


@contextlib.contextmanager
def no_distribution_checks() -> Iterator[None]:
    """Torch's argument checks of distributions off (SB3's policy builds a ``Categorical`` or a
    ``Normal`` per forward pass and checks its parameters and samples: checks only, no value
    changes), restored on exit."""
    dist = torch.distributions.Distribution
    before = dist._validate_args
    dist.set_default_validate_args(False)
    try:
        yield
    finally:
        dist.set_default_validate_args(before)


class Discriminator(torch.nn.Module):
    """D(s, a) as a logit: an MLP on (standardised view, encoded action)."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], space: Space) -> None:
        super().__init__()
        self.space = space
        sizes = (in_dim + space.n_actions, *hidden)
        layers: list[torch.nn.Module] = []
        for a, b in zip(sizes, sizes[1:]):
            layers += [torch.nn.Linear(a, b), torch.nn.Tanh()]
        self.net = torch.nn.Sequential(*layers, torch.nn.Linear(sizes[-1], 1))

    def encode(self, acts: np.ndarray) -> np.ndarray:
        s = self.space
        if s.discrete:
            return encode_actions(np.asarray(acts).reshape(-1, 1).astype(np.int64), True, s.n_actions)
        assert s.low is not None and s.high is not None
        return ((np.asarray(acts).reshape(-1, s.n_actions) - (s.high + s.low) / 2) / ((s.high - s.low) / 2)).astype(np.float32)

    def forward(self, x: np.ndarray, acts: np.ndarray) -> torch.Tensor:
        inp = np.concatenate([np.asarray(x, dtype=np.float32).reshape(len(x), -1), self.encode(acts)], axis=1)
        return self.net(torch.from_numpy(inp))[:, 0]


class GailCallback(BaseCallback):
    """After each rollout: update D on (expert, rollout) pairs, write its reward into the rollout
    buffer and recompute returns and advantages (PPO then trains on GAIL's reward)."""

    def __init__(self, disc: Discriminator, expert: tuple[np.ndarray, np.ndarray], cfg: GailConfig,
                 rng: np.random.Generator, seed: int, history: list[dict[str, Any]]) -> None:
        super().__init__()
        self.disc, self.expert, self.cfg, self.rng, self.seed, self.rows = disc, expert, cfg, rng, seed, history
        self.opt = torch.optim.Adam(disc.parameters(), lr=cfg.disc_lr)
        self.iteration = 0
        self.last: dict[str, float] = {}

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer  # type: ignore[attr-defined]
        obs = buf.observations.reshape(buf.buffer_size * buf.n_envs, -1)
        acts = buf.actions.reshape(len(obs), -1)
        loss, acc_e, acc_p = self._update(obs, acts)
        with torch.no_grad():
            logit = self.disc(obs, acts).numpy().astype(np.float32)
        r = np.logaddexp(0.0, logit) if self.cfg.reward == "gail" else logit  # softplus(l) = −log(1 − σ(l))
        add_reward(self, r, "charts/gail_reward", loss, acc_e, acc_p)

    def _update(self, obs: np.ndarray, acts: np.ndarray) -> tuple[float, float, float]:
        """``disc_steps`` BCE steps; returns the last loss and D's accuracy on the expert / this rollout."""
        xe, ae = self.expert
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        loss = float("nan")
        for _ in range(self.cfg.disc_steps):
            ie = self.rng.integers(len(xe), size=self.cfg.disc_batch)
            ip = self.rng.integers(len(obs), size=self.cfg.disc_batch)
            le, lp = self.disc(xe[ie], ae[ie]), self.disc(obs[ip], acts[ip])
            total = bce(le, torch.ones_like(le)) + bce(lp, torch.zeros_like(lp))
            self.opt.zero_grad()
            total.backward()
            self.opt.step()
            loss = float(total.detach())
        with torch.no_grad():
            acc_e = float((self.disc(xe, ae) > 0).float().mean())
            acc_p = float((self.disc(obs, acts) < 0).float().mean())
        return loss, acc_e, acc_p


def add_reward(cb: Any, r: np.ndarray, name: str, loss: float, acc_e: float, acc_p: float) -> None:
    """The end of an adversarial IL rollout: add the learned reward ``r`` to the callback's PPO
    rollout buffer (on top of SB3's timeout bootstrap terms), recompute returns and advantages, and
    log the iteration (env return, mean reward as ``name``, the discriminator's loss and accuracies)
    to ``cb.last`` and ``cb.rows``. Shared by GAIL and AIRL."""
    buf = cb.model.rollout_buffer
    buf.rewards += r.reshape(buf.rewards.shape).astype(np.float32)
    buf.compute_returns_and_advantage(last_values=cb.locals["values"], dones=cb.locals["dones"])
    cb.iteration += 1
    env_ret = [ep["r"] for ep in cb.model.ep_info_buffer or []]
    cb.last = {"charts/env_return": float(np.mean(env_ret)) if env_ret else float("nan"),
               name: float(r.mean()), "losses/disc": loss,
               "charts/disc_expert_acc": acc_e, "charts/disc_policy_acc": acc_p}
    cb.rows.append({"iteration": cb.iteration, "seed": cb.seed, "time/env_steps": int(cb.num_timesteps), **cb.last})


def view_env(task: TrainInputs, pcfg: PolicyConfig, mean: np.ndarray, std: np.ndarray) -> gym.Env:
    """The env as the learner sees it: Monitor (true returns, for logging only), the view, no reward."""
    env: gym.Env = Monitor(make(task.env_id, **task.env_kwargs))
    if pcfg.hide:
        env = ObservationMask(env, pcfg.hide)
    if pcfg.history:
        env = ActionHistory(env, pcfg.history)
    return NoReward(Standardize(env, mean, std))
