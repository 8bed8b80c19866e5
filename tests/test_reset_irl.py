"""Reset-based IRL: episodes start from demonstration states (their time, their view with its
history) at the configured rate, the env's own reset otherwise; it refuses demonstrations or envs
without simulator states; no expert queries; slow: it reaches the expert on cartpole/easy and, at
300k env steps, on Reacher-v5, and learns hopper/easy (short of the expert at the default budget)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from alice_il.algorithms.api import Member, TrainInputs, resolve
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.reset_irl import ResetIrlConfig, _reset_env
from alice_il.data import collect_demos
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig, from_dict
from alice_il.experiments.presets import apply_preset
from alice_il.experiments.runner import run_cell
from alice_il.policies import PolicyConfig, features
from alice_il.types import DataError, flatten

TINY = {"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2, "disc_steps": 2, "disc_batch": 32}
CARTPOLE = space_of(make("CartPole-v1"))


def test_config_is_checked() -> None:
    spec = resolve("reset-irl")
    with pytest.raises(ConfigError, match="reset_prob"):
        spec.parse({"reset_prob": 1.5}, BCConfig())
    with pytest.raises(ConfigError, match="reward must be one of"):
        spec.parse({"reward": "airl"}, BCConfig())
    assert spec.needs == {"demos", "sim_state"}
    assert spec.parse({}, BCConfig()) == ResetIrlConfig() and ResetIrlConfig().reset_prob == 0.5


def _task(demos: Any, sim_state: bool = True, **policy: Any) -> TrainInputs:
    bc = BCConfig(policy=PolicyConfig(hidden=(8,), **policy))
    return TrainInputs("CartPole-v1", {}, CARTPOLE, (Member(3, demos),), bc, sim_state)


def test_refuses_an_env_without_state_and_demonstrations_without_states(pd_expert: Any) -> None:
    spec = resolve("reset-irl")
    with_states = collect_demos("CartPole-v1", pd_expert, 2, seed=1, cache=False, record_states=True)
    with pytest.raises(ConfigError, match="needs a simulator state.*use gail"):
        spec(_task(with_states, sim_state=False), spec.parse(TINY, BCConfig()))
    without = collect_demos("CartPole-v1", pd_expert, 2, seed=1, cache=False, record_states=False)
    with pytest.raises(DataError, match="reset-irl needs simulator states"):
        spec(_task(without), spec.parse(TINY, BCConfig()))


@pytest.mark.parametrize("prob", [0.0, 1.0])
def test_episodes_start_from_demonstration_states_with_their_time_and_history(pd_expert: Any, prob: float) -> None:
    demos = collect_demos("CartPole-v1", pd_expert, 2, seed=1, cache=False, record_states=True)
    pcfg = PolicyConfig(hidden=(8,), hide=(1,), history=1).resolved(CARTPOLE)
    tx = flatten(demos, history=1)
    views = features(tx.obs, tx.prev_acts, pcfg, CARTPOLE)
    task: Any = type("T", (), {"env_id": "CartPole-v1", "env_kwargs": {}})()
    zero, one = np.zeros(views.shape[1], np.float32), np.ones(views.shape[1], np.float32)
    env = _reset_env(task, pcfg, zero, one, tx, prob, np.random.default_rng(0))
    for k in range(5):
        obs, info = env.reset(seed=10 + k)
        if prob == 0.0:
            assert "expert_reset" not in info
            np.testing.assert_allclose(obs[:3], make("CartPole-v1").reset(seed=10 + k)[0][[0, 2, 3]])
            continue
        i = info["expert_reset"]
        np.testing.assert_allclose(obs, views[i], rtol=1e-6)  # the demonstration's view, previous action included
        assert env.get_wrapper_attr("_elapsed_steps") == tx.t[i]  # the time limit counts from the step's time
        raw, r, *_ = env.step(1)
        assert r == 0.0 and raw[3:].tolist() == [0.0, 1.0]


def test_row_counts_resets_and_env_steps_without_queries() -> None:
    cfg = RunConfig(env="CartPole-v1", algo="reset-irl", demos=3, steps=100, eval_episodes=3, heldout=1,
                    hidden=(16,), params={**TINY, "reset_prob": 1.0})
    row = run_cell(cfg, [0], progress=False)[0]
    assert row["expert_queries"] == 0 and row["env_steps"] == 256 and row["reset_irl_iterations"] == 2
    assert row["reset_irl_expert_resets"] >= 2 and row["reset_irl_wall_s"] > 0  # every episode, one per env at least


def _preset(name: str, **kw: Any) -> RunConfig:
    return from_dict(RunConfig, apply_preset({"preset": name, "algo": "reset-irl", **kw}))


@pytest.mark.slow
def test_reset_irl_reaches_the_expert_on_cartpole_easy() -> None:
    """The default budget (100k env steps) on cartpole/easy, two calibration seeds."""
    rows = run_cell(_preset("cartpole/easy", eval_episodes=20), [0, 1], progress=False)
    assert min(r["return_mean"] for r in rows) >= 475
    assert all(r["expert_queries"] == 0 for r in rows)


@pytest.mark.slow
def test_reset_irl_reaches_the_expert_on_reacher_at_300k_env_steps(reacher_cell: Any) -> None:
    """`easy-mujoco`'s Reacher-v5 cell (25 demonstrations, MLP (512, 512)) at a stated budget of
    300k env steps (the default, 100k, reaches a score of 0.82), calibration seed 0, 20 evaluation
    episodes: measured −6.00 against the expert's −3.75 (random −42.9), a normalised score of 0.94,
    in about 5.5 CPU minutes (studies/zq-reacher)."""
    row = run_cell(replace(reacher_cell, algo="reset-irl", params={"timesteps": 300_000}, eval_episodes=20), [0],
                   progress=False)[0]
    assert row["expert_queries"] == 0 and row["env_steps"] >= 300_000
    assert row["normalized_score"] >= 0.9


@pytest.mark.slow
def test_reset_irl_learns_hopper_easy_at_the_default_budget() -> None:
    """The default budget (100k env steps) on hopper/easy, calibration seed 0, 10 evaluation
    episodes: far above random but far from the expert (measured 658.5 against 3527.8, random
    14.7, about 15 min here: studies/reset-irl-calibrate)."""
    row = run_cell(_preset("hopper/easy", eval_episodes=10), [0], progress=False)[0]
    assert row["return_mean"] > 20 * row["random_return_mean"]
    assert row["expert_queries"] == 0 and row["reset_irl_expert_resets"] > 0
