"""AIRL: the discriminator's form (f = g + γ h(s') − h(s), logit D = f − log π), the
demonstrations as transitions, the rollout's next views, no expert queries and the cost fields;
the rewards read from f; the initial std of continuous policies; slow: it reaches the expert on
cartpole/easy at the default budget and on Reacher-v5 at a stated setting."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch

from alice_il.algorithms.airl import AirlConfig, expert_transitions
from alice_il.algorithms.airl_nets import AirlCallback, AirlReward, airl_logit, policy_reward
from alice_il.algorithms.api import Member, TrainInputs, resolve
from alice_il.algorithms.bc import BCConfig
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig, from_dict
from alice_il.experiments.presets import apply_preset
from alice_il.experiments.runner import run_cell
from alice_il.policies import PolicyConfig
from alice_il.types import Policy, Trajectory

TINY = {"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2, "disc_steps": 2, "disc_batch": 32}
CARTPOLE = space_of(make("CartPole-v1"))


def test_config_is_checked() -> None:
    spec = resolve("airl")
    with pytest.raises(ConfigError, match="reward must be one of 'logit', 'gail', 'f'; got 'survival'"):
        spec.parse({"reward": "survival"}, BCConfig())
    with pytest.raises(ConfigError, match="gamma"):
        spec.parse({"gamma": 1.5}, BCConfig())
    with pytest.raises(ConfigError, match="log_std_init"):
        spec.parse({"log_std_init": float("nan")}, BCConfig())
    assert spec.needs == {"demos"}
    assert spec.parse({}, BCConfig()) == AirlConfig()


def test_logit_is_the_log_odds_of_airls_discriminator() -> None:
    f, log_pi = torch.tensor([0.3, -1.2, 2.0]), torch.log(torch.tensor([0.5, 0.1, 0.9]))
    d = torch.exp(f) / (torch.exp(f) + torch.exp(log_pi))  # D = exp f / (exp f + π)
    torch.testing.assert_close(torch.sigmoid(airl_logit(f, log_pi)), d)


def test_policy_rewards_are_the_logit_its_softplus_and_f() -> None:
    """"logit" is log D − log(1 − D); "gail" is −log(1 − D), never negative; "f" ignores log π."""
    f, log_pi = np.array([0.3, -30.0, 2.0], np.float32), np.log(np.array([0.5, 0.1, 0.9], np.float32))
    d = 1 / (1 + np.exp(-(f.astype(np.float64) - log_pi)))
    np.testing.assert_allclose(policy_reward(f, log_pi, "logit"), np.log(d) - np.log1p(-d), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(policy_reward(f, log_pi, "gail"), -np.log1p(-d), rtol=1e-5, atol=1e-12)
    assert (policy_reward(f, log_pi, "gail") >= 0).all() and policy_reward(f, log_pi, "gail")[1] < 1e-11
    np.testing.assert_array_equal(policy_reward(f, log_pi, "f"), f)
    assert {policy_reward(f, log_pi, k).dtype for k in ("logit", "gail", "f")} == {np.dtype(np.float32)}


@pytest.mark.parametrize("state_only", [False, True])
def test_f_is_g_plus_discounted_potential_difference_and_h_vanishes_at_termination(state_only: bool) -> None:
    torch.manual_seed(0)
    net = AirlReward(3, (8,), CARTPOLE, 0.9, state_only)
    x, x2 = np.random.default_rng(0).normal(size=(2, 4, 3)).astype(np.float32)
    acts, done = np.array([0, 1, 1, 0]), np.array([0.0, 0.0, 1.0, 1.0], np.float32)
    with torch.no_grad():
        g = net.g(torch.from_numpy(x))[:, 0] if state_only else net.g(x, acts)
        h, h2 = net.h(torch.from_numpy(x))[:, 0], net.h(torch.from_numpy(x2))[:, 0]
        f = net(x, acts, x2, done)
    torch.testing.assert_close(f, g + 0.9 * torch.tensor([1.0, 1.0, 0.0, 0.0]) * h2 - h)
    with torch.no_grad():  # g reads the action unless state_only
        changed = net(x, 1 - acts, x2, done)
    assert torch.equal(changed, f) == state_only


def test_expert_transitions_next_view_carries_the_executed_action_and_done_only_where_terminated() -> None:
    obs = np.arange(8, dtype=np.float32).reshape(4, 2)
    ended = Trajectory(obs=obs, acts=np.array([1, 0, 1]), labels=np.array([1, 1, 1]), rews=np.zeros(3),
                       terminated=True, truncated=False)
    cut = Trajectory(obs=obs[:3], acts=np.array([0, 1]), labels=np.array([0, 1]), rews=np.zeros(2),
                     terminated=False, truncated=True)
    space = replace(CARTPOLE, obs_shape=(2,))
    pcfg = PolicyConfig(hidden=(4,), history=1).resolved(space)
    x, labels, x2, done = expert_transitions([ended, cut], pcfg, space)
    assert labels.tolist() == [1, 1, 1, 0, 1]  # the expert's labels, not the executed actions
    assert done.tolist() == [0, 0, 1, 0, 0]  # a truncated trajectory's last step is not terminal
    np.testing.assert_array_equal(x2[:, :2], np.concatenate([obs[1:], obs[1:3]]))
    # the next view's previous action is the action executed at this step (one-hot), the view's the one before
    assert x2[:, 2:].argmax(1).tolist() == [1, 0, 1, 0, 1]
    assert x[:, 2:].argmax(1).tolist() == [0, 1, 0, 0, 0]  # before a trajectory's first step: action 0, as in the env


def test_rollout_next_view_is_the_terminal_observation_and_only_termination_is_absorbing() -> None:
    cb = AirlCallback(AirlReward(2, (4,), CARTPOLE, 0.99, False), (), AirlConfig(), CARTPOLE,
                       np.random.default_rng(0), 0, [])
    cb._on_rollout_start()
    reset_obs = np.full((3, 2), 9.0, np.float32)
    infos = [{}, {"terminal_observation": np.ones(2, np.float32)},
             {"terminal_observation": np.full(2, 2.0, np.float32), "TimeLimit.truncated": True}]
    cb.locals = {"new_obs": reset_obs, "dones": np.array([False, True, True]), "infos": infos}
    cb._on_step()
    assert cb.next_obs[0].tolist() == [[9, 9], [1, 1], [2, 2]]
    assert cb.term[0].tolist() == [0, 1, 0]
    assert reset_obs[1].tolist() == [9, 9]  # the vec env's own array is not written into


def test_row_cost_fields_no_queries_on_the_history_view() -> None:
    cfg = RunConfig(env="CartPole-v1", algo="airl", demos=3, steps=100, eval_episodes=3, heldout=1, hidden=(16,),
                    history=1, params=TINY)
    row = run_cell(cfg, [0], progress=False)[0]
    assert row["expert_queries"] == 0 and row["env_steps"] == 256 and row["airl_iterations"] == 2
    assert row["airl_wall_s"] > 0 and row["airl_reward_kind"] == "gail" and row["history"] == 1


def _pendulum_task(action_scale: float, hide: tuple[int, ...] = ()) -> tuple[TrainInputs, BCConfig]:
    """One random Pendulum-v1 demonstration of 20 steps, actions uniform in ±``action_scale``."""
    rng = np.random.default_rng(0)
    acts = rng.uniform(-action_scale, action_scale, size=(20, 1)).astype(np.float32)
    demo = Trajectory(obs=rng.normal(size=(21, 3)).astype(np.float32), acts=acts, labels=acts, rews=np.zeros(20),
                      terminated=False, truncated=True)
    bc = BCConfig(policy=PolicyConfig(hidden=(8,), hide=hide))
    return TrainInputs("Pendulum-v1", {}, space_of(make("Pendulum-v1")), (Member(5, [demo]),), bc), bc


def test_continuous_actions_return_a_policy_on_the_view() -> None:
    task, bc = _pendulum_task(action_scale=2.0, hide=(2,))
    spec = resolve("airl")
    res = spec(task, spec.parse({**TINY, "state_only": True}, bc))
    pol: Any = res.policies[0]
    assert isinstance(pol, Policy)
    out = pol.act(np.zeros((4, 3), np.float32), np.zeros((4, 0, 1), np.float32))
    assert out.shape == (4, 1) and out.dtype == np.float32
    assert [h["iteration"] for h in res.history] == [1, 2] and all(np.isfinite(h["losses/disc"]) for h in res.history)


@pytest.mark.parametrize("log_std_init", [0.0, -2.5])
def test_log_std_init_sets_the_gaussian_policys_initial_std(log_std_init: float) -> None:
    """PPO's Gaussian starts at σ = exp(log_std_init) (SB3's default 0 is σ = 1 in action units);
    TINY's 8 Adam steps of PPO move it by at most a few learning rates."""
    task, bc = _pendulum_task(action_scale=0.1)
    spec = resolve("airl")
    pol: Any = spec(task, spec.parse({**TINY, "log_std_init": log_std_init}, bc)).policies[0]
    np.testing.assert_allclose(pol.sb3.log_std.detach().numpy(), [log_std_init], atol=0.01)


def test_log_std_init_changes_nothing_for_discrete_actions() -> None:
    cfg = RunConfig(env="CartPole-v1", algo="airl", demos=3, steps=100, eval_episodes=3, heldout=1, hidden=(16,),
                    params=TINY)
    a, b = (run_cell(c, [0], progress=False)[0] for c in (cfg, replace(cfg, params={**TINY, "log_std_init": -3.0})))
    same = ("return_mean", "mismatch", "action_distance", "airl_train_env_return", "airl_disc_expert_acc",
            "airl_disc_policy_acc")
    assert [a[k] for k in same] == [b[k] for k in same]


def _preset(name: str, **kw: Any) -> RunConfig:
    return from_dict(RunConfig, apply_preset({"preset": name, "algo": "airl", **kw}))


@pytest.mark.slow
def test_airl_reaches_the_expert_on_cartpole_easy_at_the_default_budget() -> None:
    """The defaults (GAIL's reward and budget, 100k env steps) on cartpole/easy, calibration seed
    0: the expert's 500 (seeds 0–4 all return 500 on 50 episodes: studies/airl-reward)."""
    row = run_cell(_preset("cartpole/easy", eval_episodes=20), [0], progress=False)[0]
    assert row["return_mean"] >= 475
    assert row["expert_queries"] == 0 and row["env_steps"] == 100_352


@pytest.mark.slow
def test_airl_reaches_the_expert_on_reacher_with_a_small_initial_std(reacher_cell: Any) -> None:
    """`easy-mujoco`'s Reacher-v5 cell (25 demonstrations, MLP (512, 512)), calibration seed 0, 20
    evaluation episodes, at a stated setting: PPO on f alone (imitation's convention) from σ = e⁻²,
    200k env steps. Measured −6.50 against the expert's −3.75 (random −42.9), a normalised score of
    0.93, in about 4 CPU minutes; at the defaults (σ = 1 against the expert's actions of about 0.04,
    the softplus reward) the same seed ends below random (studies/zq-reacher)."""
    params = {"reward": "f", "log_std_init": -2.0, "timesteps": 200_000}
    row = run_cell(replace(reacher_cell, algo="airl", params=params, eval_episodes=20), [0], progress=False)[0]
    assert row["expert_queries"] == 0 and row["env_steps"] >= 200_000
    assert row["normalized_score"] >= 0.9
