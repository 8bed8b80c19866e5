"""Reset-based IRL (Swamy, Wu, Choudhury, Bagnell & Wu 2023, *Inverse Reinforcement Learning
without Reinforcement Learning*; their practical algorithm FILTER): adversarial IRL whose
policy-search step starts episodes from states of the demonstrations, so the learner's RL never
has to explore from scratch to reach where the expert goes.

    D ← small MLP; π ← PPO actor-critic (the run's hidden sizes), both on the learner's view
    every training episode starts, with probability ``reset_prob``, from a simulator state drawn
        uniformly from the demonstrations' steps (the expert's state distribution; the time
        limit's counter set to that step's time, the view's previous actions the demonstration's),
        otherwise from the env's own reset: the paper's mixed reset distribution
    repeat until ``timesteps`` env steps: GAIL's loop (``alice_il.algorithms.gail``): one PPO
        rollout, ``disc_steps`` discriminator steps (demonstration pairs → 1, rollout pairs → 0),
        the rollout's reward from the updated D, one PPO update
    return π in deterministic mode

The adversary, the reward, the PPO set-up, the budget convention and every GAIL param are
GAIL's; ``reset_prob = 0`` is GAIL (with this algorithm's seed stream). Needs the demonstrations'
simulator states (``needs = {"demos", "sim_state"}``). No expert queries. Evaluation starts from
the env's own initial states, as for every algorithm. Members train one after the other, each
seeded from the ``reset-irl`` stream (PPO and env seeds, the discriminator's initialisation and
minibatches, each env's reset coins and start draws), so a member's row does not depend on the
others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from alice_il import seeds as streams
from alice_il.algorithms import gail
from alice_il.algorithms.alice.nextstate import require_states
from alice_il.algorithms.api import Member, Trained, TrainInputs, TrainResult, algorithm, member_by_member
from alice_il.envs import ActionHistory, ObservationMask, make, observe, set_state
from alice_il.learner_config import PolicyConfig
from alice_il.types import Transitions, check_range

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import DummyVecEnv

# torch, SB3 and GAIL's machinery (gail_nets.py) are imported where they are used: this module and
# its config import without torch, so the command line checks a run's params before torch is imported.


@dataclass(frozen=True)
class ResetIrlConfig(gail.GailConfig):
    """Reset-based IRL settings: GAIL's, and how often an episode starts from a demonstration state."""

    reset_prob: float = 0.5
    """Probability that a training episode starts from a demonstration state (uniform over the
    demonstrations' steps) instead of the env's own reset (the paper's mixture: 0.5)."""

    def check(self) -> None:
        super().check()
        check_range("reset_prob", self.reset_prob, 0, 1)


class ExpertReset(gym.Wrapper):
    """On reset, with probability ``prob``, restore the simulator to a demonstration step's state
    (its time, and its previous actions in the history wrapper) and return the view there."""

    def __init__(self, env: gym.Env, base: gym.Env, starts: Transitions, prob: float, rng: np.random.Generator,
                 mask: ObservationMask | None, hist: ActionHistory | None) -> None:
        super().__init__(env)
        self.base, self.starts, self.prob, self.rng, self.mask, self.hist = base, starts, prob, rng, mask, hist
        self.expert_resets = 0

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(**kwargs)
        if self.rng.random() >= self.prob:
            return obs, info
        i = int(self.rng.integers(len(self.starts.obs)))
        assert self.starts.states is not None
        set_state(self.base, self.starts.states[i], int(self.starts.t[i]))
        view = observe(self.base)
        if self.mask is not None:
            view = self.mask.observation(view)
        if self.hist is not None:
            self.hist._prev[0] = self.starts.prev_acts[i]
            view = self.hist._obs(view)
        self.expert_resets += 1
        return view, {**info, "expert_reset": i}


def _reset_env(task: TrainInputs, pcfg: PolicyConfig, mean: np.ndarray, std: np.ndarray, starts: Transitions,
               prob: float, rng: np.random.Generator) -> gym.Env:
    """GAIL's view env (Monitor, mask, history, standardised, no reward) with expert resets under the view."""
    from stable_baselines3.common.monitor import Monitor

    from alice_il.algorithms.gail_nets import NoReward, Standardize

    base: gym.Env = Monitor(make(task.env_id, **task.env_kwargs))
    env, mask, hist = base, None, None
    if pcfg.hide:
        env = mask = ObservationMask(env, pcfg.hide)
    if pcfg.history:
        env = hist = ActionHistory(env, pcfg.history)
    return NoReward(Standardize(ExpertReset(env, base, starts, prob, rng, mask, hist), mean, std))


def _expert_resets(venv: DummyVecEnv) -> int:
    total = 0
    for env in venv.envs:
        e: Any = env
        while not isinstance(e, ExpertReset):
            e = e.env
        total += e.expert_resets
    return total


def _train_member(task: TrainInputs, member: Member, cfg: ResetIrlConfig) -> tuple[Trained, list[dict[str, Any]]]:
    """Reset-based IRL for one member: its demonstrations and their states, its seeds."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv

    from alice_il.algorithms.gail_nets import Discriminator, GailCallback

    t0 = time.perf_counter()
    pcfg, tx, x, mean, std = gail.demo_view(task, member)
    expert = (((x - mean) / std).astype(np.float32), np.asarray(tx.labels))
    with torch.random.fork_rng():
        torch.manual_seed(streams.torch_seed(member.seed, "reset-irl", 1))
        disc = Discriminator(x.shape[1], tuple(cfg.disc_hidden), task.space)
    venv = DummyVecEnv([lambda i=i: _reset_env(task, pcfg, mean, std, tx, cfg.reset_prob,  # type: ignore[misc]
                                               streams.rng(member.seed, "reset-irl", 3, i))
                        for i in range(cfg.n_envs)])
    hidden = list(pcfg.hidden)
    model = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}},
                seed=streams.reset_seed(member.seed, "reset-irl", 0), device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default makes a /tmp/SB3-* folder per learn()
    rows: list[dict[str, Any]] = []
    cb = GailCallback(disc, expert, cfg, streams.rng(member.seed, "reset-irl", 2), member.seed, rows)
    model.learn(total_timesteps=cfg.timesteps, callback=cb)
    resets = _expert_resets(venv)
    venv.close()
    info = {"env_steps": int(model.num_timesteps), "reset_irl_wall_s": time.perf_counter() - t0,
            "reset_irl_iterations": cb.iteration, "reset_irl_expert_resets": resets,
            "reset_irl_train_env_return": cb.last.get("charts/env_return"),
            "reset_irl_disc_expert_acc": cb.last.get("charts/disc_expert_acc"),
            "reset_irl_disc_policy_acc": cb.last.get("charts/disc_policy_acc")}
    return Trained(gail.GailPolicy(model.policy, pcfg, task.space, mean, std), info), rows


@algorithm("reset-irl", config=ResetIrlConfig, needs={"demos", "sim_state"}, batched=False,
           no_state_hint="use gail, which starts every episode from the env's own reset",
           smoke_params={"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
                         "disc_steps": 2, "disc_batch": 32})
def train(task: TrainInputs, cfg: ResetIrlConfig) -> TrainResult:
    """Reset-based IRL (FILTER): GAIL whose PPO episodes start from demonstration states half the time (no expert queries)."""
    cfg.check()
    for member in task.members:
        require_states(member.demos, "reset-irl")
    return member_by_member(task, lambda member: _train_member(task, member, cfg))
