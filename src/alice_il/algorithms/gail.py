"""GAIL (Ho & Ermon 2016): a discriminator tells expert (s, a*) pairs from the policy's (s, a)
pairs, and the policy is trained by RL (PPO from Stable-Baselines3) on the discriminator's reward.

    D ← small MLP; π ← PPO actor-critic (the run's hidden sizes), both on the learner's view
    repeat until ``timesteps`` env steps:
        roll out π for one PPO rollout (``n_envs`` × ``n_steps`` steps; the env's reward is
        replaced by 0 before PPO sees it)
        D ← ``disc_steps`` minibatch steps of binary cross-entropy: the demonstrations'
            (view, expert label) pairs → 1, the rollout's (view, action) pairs → 0
        reward of every rollout step from the updated D: −log(1 − D(s, a)) (``reward = "gail"``)
            or log D − log(1 − D) (``"logit"``); returns and advantages recomputed
        π ← one PPO update on that rollout
    return π in deterministic mode

No expert queries: only the run's demonstrations and the simulator. The policy and the
discriminator see the run's observation view (hidden indices dropped, the previous ``history``
actions appended, standardised by the demonstrations' feature mean and std, as BC does).
Not initialised by BC. Members train one after the other, each seeded from the ``gail`` stream
(PPO and env seeds, discriminator initialisation, discriminator minibatches), so a member's
row does not depend on the others.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.envs import ActionHistory, ObservationMask, Space, make
from alice_il.envs.wrappers import encode_actions
from alice_il.policies import PolicyConfig, features
from alice_il.types import Transitions, check_choice, check_range, flatten

REWARDS = ("gail", "logit")


@dataclass(frozen=True)
class GailConfig:
    """GAIL settings (PPO's and the discriminator's)."""

    timesteps: int = 100_000
    """Env steps of PPO per member (the RL budget; rounded up to whole rollouts)."""
    n_envs: int = 8
    """Parallel envs of a PPO rollout (one process, ``DummyVecEnv``)."""
    n_steps: int = 256
    """Steps per env and rollout: a rollout (and a discriminator update) every n_envs · n_steps steps."""
    batch_size: int = 256
    """PPO minibatch size."""
    n_epochs: int = 10
    """PPO epochs per rollout."""
    learning_rate: float = 3e-4
    """PPO's Adam learning rate."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE λ."""
    ent_coef: float = 0.0
    """PPO entropy bonus."""
    reward: str = "gail"
    """Reward from D = P(expert | s, a): "gail" = −log(1 − D) (≥ 0) or "logit" = log D − log(1 − D)."""
    disc_hidden: tuple[int, ...] = (64, 64)
    """Discriminator MLP hidden sizes (tanh)."""
    disc_lr: float = 3e-4
    """Discriminator Adam learning rate."""
    disc_steps: int = 8
    """Discriminator minibatch steps per rollout."""
    disc_batch: int = 256
    """Expert pairs and policy pairs per discriminator minibatch (each)."""

    def check(self) -> None:
        check_range("timesteps", self.timesteps, 1, 10**9, integer=True)
        check_range("n_envs", self.n_envs, 1, 256, integer=True)
        check_range("n_steps", self.n_steps, 2, 10**6, integer=True)
        check_range("batch_size", self.batch_size, 2, 10**6, integer=True)
        check_range("n_epochs", self.n_epochs, 1, 1000, integer=True)
        check_range("learning_rate", self.learning_rate, 0, 1, lo_open=True)
        check_range("gamma", self.gamma, 0, 1)
        check_range("gae_lambda", self.gae_lambda, 0, 1)
        check_range("ent_coef", self.ent_coef, 0)
        check_choice("reward", self.reward, REWARDS)
        for h in self.disc_hidden:
            check_range("disc_hidden", h, 1, 100_000, integer=True)
        check_range("disc_lr", self.disc_lr, 0, 1, lo_open=True)
        check_range("disc_steps", self.disc_steps, 0, 10**6, integer=True)
        check_range("disc_batch", self.disc_batch, 1, 10**6, integer=True)


class _Standardize(gym.ObservationWrapper):
    """(view − mean) / std with fixed statistics (the demonstrations')."""

    def __init__(self, env: gym.Env, mean: np.ndarray, std: np.ndarray) -> None:
        super().__init__(env)
        self.mean, self.std = mean, std
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, mean.shape, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:  # float32 throughout: no extra copy
        return ((np.asarray(observation, dtype=np.float32) - self.mean) / self.std).astype(np.float32, copy=False)


class _NoReward(gym.RewardWrapper):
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


@dataclass
class GailPolicy:
    """The trained PPO actor in deterministic mode, reading the run's view (implements ``Policy``)."""

    sb3: Any  # stable_baselines3 ActorCriticPolicy
    pcfg: PolicyConfig
    space: Space
    mean: np.ndarray
    std: np.ndarray

    @property
    def history(self) -> int:
        return self.pcfg.history

    def act(self, obs: np.ndarray, prev_actions: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        x = (features(obs, prev_actions, self.pcfg, self.space) - self.mean) / self.std
        acts, _ = self.sb3.predict(x.astype(np.float32), deterministic=True)
        return np.asarray(acts).astype(np.int64 if self.space.discrete else np.float32)


class _GailCallback(BaseCallback):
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
        buf.rewards += r.reshape(buf.rewards.shape).astype(np.float32)  # on top of SB3's timeout bootstrap terms
        buf.compute_returns_and_advantage(last_values=self.locals["values"], dones=self.locals["dones"])
        self.iteration += 1
        env_ret = [ep["r"] for ep in self.model.ep_info_buffer or []]
        self.last = {"charts/env_return": float(np.mean(env_ret)) if env_ret else float("nan"),
                     "charts/gail_reward": float(r.mean()), "losses/disc": loss,
                     "charts/disc_expert_acc": acc_e, "charts/disc_policy_acc": acc_p}
        self.rows.append({"iteration": self.iteration, "seed": self.seed, "time/env_steps": int(self.num_timesteps),
                          **self.last})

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


def _view_env(task: TrainInputs, pcfg: PolicyConfig, mean: np.ndarray, std: np.ndarray) -> gym.Env:
    """The env as the learner sees it: Monitor (true returns, for logging only), the view, no reward."""
    env: gym.Env = Monitor(make(task.env_id, **task.env_kwargs))
    if pcfg.hide:
        env = ObservationMask(env, pcfg.hide)
    if pcfg.history:
        env = ActionHistory(env, pcfg.history)
    return _NoReward(_Standardize(env, mean, std))


def demo_view(task: TrainInputs, member: Member) -> tuple[PolicyConfig, Transitions, np.ndarray, np.ndarray, np.ndarray]:
    """A member's demonstrations in the learner's view: the resolved policy settings, the
    transitions, their features and the features' mean and std (a std below 1e-6 is 1)."""
    pcfg = task.bc.policy.resolved(task.space)
    tx = flatten(member.demos, history=pcfg.history)
    x = features(tx.obs, tx.prev_acts, pcfg, task.space)
    mean, std = x.mean(0).astype(np.float32), np.where(x.std(0) < 1e-6, 1.0, x.std(0)).astype(np.float32)
    return pcfg, tx, x, mean, std


def _train_member(task: TrainInputs, member: Member, cfg: GailConfig) -> tuple[Trained, list[dict[str, Any]]]:
    """GAIL for one member: its demonstrations, its seeds; returns its policy and history."""
    t0 = time.perf_counter()
    pcfg, tx, x, mean, std = demo_view(task, member)
    expert = (((x - mean) / std).astype(np.float32), np.asarray(tx.labels))
    with torch.random.fork_rng():
        torch.manual_seed(streams.torch_seed(member.seed, "gail", 1))
        disc = Discriminator(x.shape[1], tuple(cfg.disc_hidden), task.space)
    venv = RolloutVecEnv([lambda: _view_env(task, pcfg, mean, std) for _ in range(cfg.n_envs)])
    hidden = list(pcfg.hidden)
    model = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}}, seed=streams.reset_seed(member.seed, "gail", 0),
                device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp/SB3-* folder per learn()
    rows: list[dict[str, Any]] = []
    cb = _GailCallback(disc, expert, cfg, streams.rng(member.seed, "gail", 2), member.seed, rows)
    with no_distribution_checks():
        model.learn(total_timesteps=cfg.timesteps, callback=cb)
    venv.close()
    wall = time.perf_counter() - t0
    info = {"env_steps": int(model.num_timesteps), "gail_wall_s": wall, "gail_iterations": cb.iteration,
            "gail_reward_kind": cfg.reward, "gail_train_env_return": cb.last.get("charts/env_return"),
            "gail_disc_expert_acc": cb.last.get("charts/disc_expert_acc"),
            "gail_disc_policy_acc": cb.last.get("charts/disc_policy_acc")}
    return Trained(GailPolicy(model.policy, pcfg, task.space, mean, std), info), rows


@algorithm("gail", config=GailConfig, needs={"demos"}, batched=False,
           smoke_params={"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
                         "disc_steps": 2, "disc_batch": 32})
def train(task: TrainInputs, cfg: GailConfig) -> TrainResult:
    """GAIL: adversarial imitation with PPO on the discriminator's reward (no expert queries)."""
    cfg.check()
    return member_by_member(task, lambda member: _train_member(task, member, cfg))
