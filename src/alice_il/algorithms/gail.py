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

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.envs import Space
from alice_il.learner_config import PolicyConfig, features
from alice_il.types import Transitions, check_choice, check_range, flatten

# The torch / SB3 machinery (gail_nets.py) is imported where it is used: this module and its config
# import without torch, so the command line checks a run's params before torch is imported.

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
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from alice_il.algorithms.gail_nets import (
        Discriminator,
        GailCallback,
        RolloutVecEnv,
        no_distribution_checks,
        view_env,
    )

    t0 = time.perf_counter()
    pcfg, tx, x, mean, std = demo_view(task, member)
    expert = (((x - mean) / std).astype(np.float32), np.asarray(tx.labels))
    with torch.random.fork_rng():
        torch.manual_seed(streams.torch_seed(member.seed, "gail", 1))
        disc = Discriminator(x.shape[1], tuple(cfg.disc_hidden), task.space)
    venv = RolloutVecEnv([lambda: view_env(task, pcfg, mean, std) for _ in range(cfg.n_envs)])
    hidden = list(pcfg.hidden)
    model = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}}, seed=streams.reset_seed(member.seed, "gail", 0),
                device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp/SB3-* folder per learn()
    rows: list[dict[str, Any]] = []
    cb = GailCallback(disc, expert, cfg, streams.rng(member.seed, "gail", 2), member.seed, rows)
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
