"""AIRL (Fu, Luo & Levine 2018): adversarial inverse RL. The discriminator has the form

    D(s, a, s') = exp f(s, a, s') / (exp f(s, a, s') + π(a | s)),   f = g(s, a) + γ h(s') − h(s)

(logit D = f − log π(a | s)), and the policy is trained by RL (PPO from Stable-Baselines3, as in
GAIL) on the reward log D − log(1 − D) = f − log π.

    g, h ← small MLPs; π ← PPO actor-critic (the run's hidden sizes), all on the learner's view
    repeat until ``timesteps`` env steps:
        roll out π for one PPO rollout (``n_envs`` × ``n_steps`` steps, env reward replaced by 0),
            recording every step's next view and whether it terminated (h(s') = 0 there)
        (g, h) ← ``disc_steps`` minibatch steps of binary cross-entropy on logit D: the
            demonstrations' (view, expert label, next view) → 1, the rollout's → 0, with
            log π(a | s) from the current policy (the rollout's own log-probabilities)
        reward of every rollout step from the updated f: f − log π (``reward = "logit"``) or
            f alone (``"f"``); returns and advantages recomputed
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
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from alice_il import seeds as streams
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.algorithms.gail import Discriminator, GailPolicy, _view_env
from alice_il.envs import Space
from alice_il.policies import PolicyConfig, features
from alice_il.types import Trajectory, check_choice, check_range, flatten, previous_actions

REWARDS = ("logit", "f")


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
    reward: str = "logit"
    """PPO's reward: "logit" = log D − log(1 − D) = f − log π (the paper's) or "f" = f(s, a, s') alone."""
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
        check_choice("reward", self.reward, REWARDS)
        for h in self.disc_hidden:
            check_range("disc_hidden", h, 1, 100_000, integer=True)
        check_range("disc_lr", self.disc_lr, 0, 1, lo_open=True)
        check_range("disc_steps", self.disc_steps, 0, 10**6, integer=True)
        check_range("disc_batch", self.disc_batch, 1, 10**6, integer=True)


def _mlp(in_dim: int, hidden: tuple[int, ...]) -> torch.nn.Sequential:
    sizes = (in_dim, *hidden)
    layers: list[torch.nn.Module] = []
    for a, b in zip(sizes, sizes[1:]):
        layers += [torch.nn.Linear(a, b), torch.nn.Tanh()]
    return torch.nn.Sequential(*layers, torch.nn.Linear(sizes[-1], 1))


class AirlReward(torch.nn.Module):
    """f(s, a, s') = g(s, a) + γ (1 − done) h(s') − h(s) on standardised views."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], space: Space, gamma: float, state_only: bool) -> None:
        super().__init__()
        self.gamma, self.state_only = gamma, state_only
        self.g: torch.nn.Module = _mlp(in_dim, hidden) if state_only else Discriminator(in_dim, hidden, space)
        self.h = _mlp(in_dim, hidden)

    def forward(self, x: np.ndarray, acts: np.ndarray, x2: np.ndarray, done: np.ndarray) -> torch.Tensor:
        xt, x2t = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(x2, dtype=torch.float32)
        g = self.g(xt)[:, 0] if self.state_only else self.g(x, acts)
        alive = 1.0 - torch.as_tensor(done, dtype=torch.float32)
        return g + self.gamma * alive * self.h(x2t)[:, 0] - self.h(xt)[:, 0]


def airl_logit(f: torch.Tensor, log_pi: torch.Tensor) -> torch.Tensor:
    """logit D = log D − log(1 − D) with D = exp f / (exp f + π): f − log π."""
    return f - log_pi


class _AirlCallback(BaseCallback):
    """Records each rollout step's next view; after each rollout updates (g, h) on (expert,
    rollout) transitions, writes AIRL's reward into the rollout buffer and recomputes returns and
    advantages (PPO then trains on it)."""

    def __init__(self, net: AirlReward, expert: tuple[np.ndarray, ...], cfg: AirlConfig, space: Space,
                 rng: np.random.Generator, seed: int, history: list[dict[str, Any]]) -> None:
        super().__init__()
        self.net, self.expert, self.cfg, self.space, self.rng, self.seed, self.rows = \
            net, expert, cfg, space, rng, seed, history
        self.opt = torch.optim.Adam(net.parameters(), lr=cfg.disc_lr)
        self.iteration = 0
        self.last: dict[str, float] = {}
        self.next_obs: list[np.ndarray] = []
        self.term: list[np.ndarray] = []

    def _on_rollout_start(self) -> None:
        self.next_obs, self.term = [], []

    def _on_step(self) -> bool:
        new_obs, dones, infos = np.array(self.locals["new_obs"]), self.locals["dones"], self.locals["infos"]
        term = np.zeros(len(dones), dtype=np.float32)
        for i, done in enumerate(dones):
            if done:  # the vec env has already reset: the step's own next view is in the info
                new_obs[i] = infos[i]["terminal_observation"]
                term[i] = 0.0 if infos[i].get("TimeLimit.truncated", False) else 1.0
        self.next_obs.append(new_obs)
        self.term.append(term)
        return True

    def _expert_log_pi(self) -> np.ndarray:
        """log π(a* | s) of every expert pair under the current policy."""
        x, a = self.expert[0], self.expert[1]
        act = torch.as_tensor(a, dtype=torch.long if self.space.discrete else torch.float32)
        with torch.no_grad():
            _, logp, _ = self.model.policy.evaluate_actions(torch.as_tensor(x), act)  # type: ignore[attr-defined,operator]
        return logp.numpy().astype(np.float32)

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer  # type: ignore[attr-defined]
        n = buf.buffer_size * buf.n_envs
        pol = (buf.observations.reshape(n, -1), buf.actions.reshape(n, -1),
               np.stack(self.next_obs).reshape(n, -1), np.stack(self.term).reshape(n),
               buf.log_probs.reshape(n).astype(np.float32))
        loss, acc_e, acc_p = self._update(pol, self._expert_log_pi())
        with torch.no_grad():
            f = self.net(*pol[:4]).numpy().astype(np.float32)
        r = f - pol[4] if self.cfg.reward == "logit" else f
        buf.rewards += r.reshape(buf.rewards.shape).astype(np.float32)  # on top of SB3's timeout bootstrap terms
        buf.compute_returns_and_advantage(last_values=self.locals["values"], dones=self.locals["dones"])
        self.iteration += 1
        env_ret = [ep["r"] for ep in self.model.ep_info_buffer or []]
        self.last = {"charts/env_return": float(np.mean(env_ret)) if env_ret else float("nan"),
                     "charts/airl_reward": float(r.mean()), "losses/disc": loss,
                     "charts/disc_expert_acc": acc_e, "charts/disc_policy_acc": acc_p}
        self.rows.append({"iteration": self.iteration, "seed": self.seed, "time/env_steps": int(self.num_timesteps),
                          **self.last})

    def _update(self, pol: tuple[np.ndarray, ...], logp_e: np.ndarray) -> tuple[float, float, float]:
        """``disc_steps`` BCE steps on logit D; returns the last loss and D's accuracy on the
        expert / this rollout."""
        exp = (*self.expert, logp_e)
        bce = torch.nn.functional.binary_cross_entropy_with_logits
        loss = float("nan")
        for _ in range(self.cfg.disc_steps):
            ie = self.rng.integers(len(exp[0]), size=self.cfg.disc_batch)
            ip = self.rng.integers(len(pol[0]), size=self.cfg.disc_batch)
            le = airl_logit(self.net(*(e[ie] for e in exp[:4])), torch.from_numpy(exp[4][ie]))
            lp = airl_logit(self.net(*(p[ip] for p in pol[:4])), torch.from_numpy(pol[4][ip]))
            total = bce(le, torch.ones_like(le)) + bce(lp, torch.zeros_like(lp))
            self.opt.zero_grad()
            total.backward()
            self.opt.step()
            loss = float(total.detach())
        with torch.no_grad():
            acc_e = float((airl_logit(self.net(*exp[:4]), torch.from_numpy(exp[4])) > 0).float().mean())
            acc_p = float((airl_logit(self.net(*pol[:4]), torch.from_numpy(pol[4])) < 0).float().mean())
        return loss, acc_e, acc_p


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
    t0 = time.perf_counter()
    pcfg = task.bc.policy.resolved(task.space)
    x, labels, x2, done = expert_transitions(member.demos, pcfg, task.space)
    mean, std = x.mean(0).astype(np.float32), np.where(x.std(0) < 1e-6, 1.0, x.std(0)).astype(np.float32)
    expert = (((x - mean) / std).astype(np.float32), labels, ((x2 - mean) / std).astype(np.float32), done)
    with torch.random.fork_rng():
        torch.manual_seed(streams.torch_seed(member.seed, "airl", 1))
        net = AirlReward(x.shape[1], tuple(cfg.disc_hidden), task.space, cfg.gamma, cfg.state_only)
    venv = DummyVecEnv([lambda: _view_env(task, pcfg, mean, std) for _ in range(cfg.n_envs)])
    hidden = list(pcfg.hidden)
    model = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}}, seed=streams.reset_seed(member.seed, "airl", 0),
                device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp/SB3-* folder per learn()
    rows: list[dict[str, Any]] = []
    cb = _AirlCallback(net, expert, cfg, task.space, streams.rng(member.seed, "airl", 2), member.seed, rows)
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
    """AIRL: adversarial inverse RL, f(s, a, s') = g + γ h(s') − h(s), PPO on log D − log(1 − D) (no expert queries)."""
    cfg.check()
    return member_by_member(task, lambda member: _train_member(task, member, cfg))
