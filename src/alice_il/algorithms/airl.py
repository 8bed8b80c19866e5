"""AIRL (Fu, Luo & Levine 2018): adversarial inverse RL. The discriminator has the form

    D(s, a, s') = exp f(s, a, s') / (exp f(s, a, s') + π(a | s)),   f = g(s, a) + γ h(s') − h(s)

(logit D = f − log π(a | s)), and the policy is trained by RL (PPO from Stable-Baselines3, as in
GAIL) on GAIL's reward −log(1 − D) = softplus(f − log π) by default, or on the paper's
log D − log(1 − D) = f − log π.

    g, h ← small MLPs; π ← PPO actor-critic (the run's hidden sizes), all on the learner's view
    repeat until ``timesteps`` env steps:
        roll out π for one PPO rollout (``n_envs`` × ``n_steps`` steps, env reward replaced by 0),
            recording every step's next view and whether it terminated (h(s') = 0 there)
        (g, h) ← ``disc_steps`` minibatch steps of binary cross-entropy on logit D: the
            demonstrations' (view, expert label, next view) → 1, the rollout's → 0, with
            log π(a | s) from the current policy (the rollout's own log-probabilities)
        reward of every rollout step from the updated f: −log(1 − D) = softplus(f − log π)
            (``reward = "gail"``, ≥ 0, GAIL's), f − log π (``"logit"``, the paper's) or f alone
            (``"f"``); returns and advantages recomputed
        π ← one PPO update on that rollout
    return π in deterministic mode

No expert queries: only the run's demonstrations and the simulator. The view, the PPO set-up,
the budget convention (``timesteps`` rounded up to whole rollouts) and the returned policy are
GAIL's (``alice_il.algorithms.gail``). Members train one after the other, each seeded from the
``airl`` stream (PPO and env seeds, the reward net's initialisation, its minibatches), so a
member's row does not depend on the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.algorithms.gail import GailPolicy
from alice_il.envs import Space
from alice_il.learner_config import PolicyConfig, features
from alice_il.types import Trajectory, check_choice, check_range, flatten, previous_actions

# The torch / SB3 machinery (airl_nets.py) is imported where it is used: this module and its config
# import without torch, so the command line checks a run's params before torch is imported.

REWARDS = ("logit", "gail", "f")


@dataclass(frozen=True)
class AirlConfig:
    """AIRL settings (PPO's, as GAIL's, and the reward net's)."""

    timesteps: int = 100_000
    """Env steps of PPO per member (the RL budget; rounded up to whole rollouts)."""
    n_envs: int = 8
    """Parallel envs of a PPO rollout (one process, ``DummyVecEnv``)."""
    n_steps: int = 256
    """Steps per env and rollout: a rollout (and a reward-net update) every n_envs · n_steps steps."""
    batch_size: int = 256
    """PPO minibatch size."""
    n_epochs: int = 10
    """PPO epochs per rollout."""
    learning_rate: float = 3e-4
    """PPO's Adam learning rate."""
    gamma: float = 0.99
    """Discount factor (PPO's and the shaping term γ h(s') − h(s))."""
    gae_lambda: float = 0.95
    """GAE λ."""
    ent_coef: float = 0.0
    """PPO entropy bonus."""
    log_std_init: float = 0.0
    """Initial log standard deviation of PPO's Gaussian policy (continuous actions only; SB3's
    default 0, i.e. σ = 1 in the env's action units, whatever the expert's action scale)."""
    reward: str = "gail"
    """PPO's reward: "gail" = −log(1 − D) = softplus(f − log π) (GAIL's default, ≥ 0), "logit" =
    log D − log(1 − D) = f − log π (the paper's) or "f" = f(s, a, s') alone."""
    state_only: bool = False
    """g(s) instead of g(s, a) (the paper's disentangled reward)."""
    disc_hidden: tuple[int, ...] = (64, 64)
    """Hidden sizes of the g and h MLPs (tanh)."""
    disc_lr: float = 3e-4
    """The reward net's Adam learning rate."""
    disc_steps: int = 8
    """Reward-net minibatch steps per rollout."""
    disc_batch: int = 256
    """Expert transitions and policy transitions per reward-net minibatch (each)."""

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
        check_range("log_std_init", self.log_std_init, -20, 5)
        check_choice("reward", self.reward, REWARDS)
        for h in self.disc_hidden:
            check_range("disc_hidden", h, 1, 100_000, integer=True)
        check_range("disc_lr", self.disc_lr, 0, 1, lo_open=True)
        check_range("disc_steps", self.disc_steps, 0, 10**6, integer=True)
        check_range("disc_batch", self.disc_batch, 1, 10**6, integer=True)


def expert_transitions(demos: list[Trajectory], pcfg: PolicyConfig, space: Space
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The demonstrations as (view, expert label, next view, terminated) rows, views unstandardised;
    a next view's previous actions are the executed ones, as the env's history wrapper appends."""
    tx = flatten(demos, history=pcfg.history)
    x = features(tx.obs, tx.prev_acts, pcfg, space)
    nxt_prev = np.concatenate([previous_actions(np.concatenate([tr.acts, tr.acts[-1:]]), pcfg.history)[1:]
                               for tr in demos])
    x2 = features(tx.next_obs, nxt_prev, pcfg, space)
    done = np.concatenate([np.r_[np.zeros(len(tr) - 1), float(tr.terminated)] for tr in demos]).astype(np.float32)
    return x, np.asarray(tx.labels), x2, done


def _train_member(task: TrainInputs, member: Member, cfg: AirlConfig) -> tuple[Trained, list[dict[str, Any]]]:
    """AIRL for one member: its demonstrations, its seeds; returns its policy and history."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv

    from alice_il.algorithms.airl_nets import AirlCallback, AirlReward
    from alice_il.algorithms.gail_nets import view_env

    t0 = time.perf_counter()
    pcfg = task.bc.policy.resolved(task.space)
    x, labels, x2, done = expert_transitions(member.demos, pcfg, task.space)
    mean, std = x.mean(0).astype(np.float32), np.where(x.std(0) < 1e-6, 1.0, x.std(0)).astype(np.float32)
    expert = (((x - mean) / std).astype(np.float32), labels, ((x2 - mean) / std).astype(np.float32), done)
    with torch.random.fork_rng():
        torch.manual_seed(streams.torch_seed(member.seed, "airl", 1))
        net = AirlReward(x.shape[1], tuple(cfg.disc_hidden), task.space, cfg.gamma, cfg.state_only)
    venv = DummyVecEnv([lambda: view_env(task, pcfg, mean, std) for _ in range(cfg.n_envs)])
    hidden = list(pcfg.hidden)
    model = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}, "log_std_init": cfg.log_std_init},
                seed=streams.reset_seed(member.seed, "airl", 0),
                device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp/SB3-* folder per learn()
    rows: list[dict[str, Any]] = []
    cb = AirlCallback(net, expert, cfg, task.space, streams.rng(member.seed, "airl", 2), member.seed, rows)
    model.learn(total_timesteps=cfg.timesteps, callback=cb)
    venv.close()
    info = {"env_steps": int(model.num_timesteps), "airl_wall_s": time.perf_counter() - t0,
            "airl_iterations": cb.iteration, "airl_reward_kind": cfg.reward,
            "airl_train_env_return": cb.last.get("charts/env_return"),
            "airl_disc_expert_acc": cb.last.get("charts/disc_expert_acc"),
            "airl_disc_policy_acc": cb.last.get("charts/disc_policy_acc")}
    return Trained(GailPolicy(model.policy, pcfg, task.space, mean, std), info), rows


@algorithm("airl", config=AirlConfig, needs={"demos"}, batched=False,
           smoke_params={"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
                         "disc_steps": 2, "disc_batch": 32})
def train(task: TrainInputs, cfg: AirlConfig) -> TrainResult:
    """AIRL: adversarial inverse RL, f(s, a, s') = g + γ h(s') − h(s), PPO on −log(1 − D) (no expert queries)."""
    cfg.check()
    return member_by_member(task, lambda member: _train_member(task, member, cfg))
