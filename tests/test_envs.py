import numpy as np
import pytest

from alice_il.envs import (
    ActionHistory,
    EnvError,
    ObservationMask,
    get_state,
    make,
    observe,
    set_state,
    space_of,
)
from alice_il.envs.sim import SimulatorError

CLASSIC = ["CartPole-v1", "Acrobot-v1", "MountainCar-v0", "Pendulum-v1"]


@pytest.mark.parametrize("env_id", CLASSIC)
def test_observe_matches_reset_observation(env_id):
    env = make(env_id)
    obs, _ = env.reset(seed=1)
    np.testing.assert_allclose(observe(env), obs, rtol=1e-6)


def test_time_limit_counter_is_restored():
    env = make("CartPole-v1", max_episode_steps=10)
    env.reset(seed=0)
    set_state(env, np.zeros(4), t=9)
    _, _, term, trunc, _ = env.step(0)
    assert trunc and not term


def test_unknown_env_id_names_the_problem_and_nearest_id():
    with pytest.raises(EnvError, match="unknown or unmakeable env id 'CartPol-v1'.*CartPole-v1"):
        make("CartPol-v1")


def test_module_prefixed_env_id():
    env = make("gymnasium.envs.classic_control:CartPole-v1")
    assert space_of(env).n_actions == 2


def test_state_less_env_raises_explanatory_error():
    import gymnasium as gym

    class NoState(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (2,))
        action_space = gym.spaces.Discrete(2)

    with pytest.raises(SimulatorError, match="no simulator state for NoState"):
        get_state(NoState())


def test_action_history_and_mask_wrappers():
    env = ActionHistory(ObservationMask(make("CartPole-v1"), hide=(1,)), k=2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3 + 4,) and np.all(obs[3:] == [1, 0, 1, 0])  # zeros encode as action 0
    obs, *_ = env.step(1)
    assert np.all(obs[3:] == [0, 1, 1, 0])  # most recent first
    obs, *_ = env.step(0)
    assert np.all(obs[3:] == [1, 0, 0, 1])
    assert env.observation_space.shape == (7,)


MUJOCO = ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5", "Reacher-v5", "alice_il/AntNoContact-v5"]


@pytest.mark.parametrize("env_id", CLASSIC + MUJOCO)
def test_restored_state_replays_identically(env_id, assert_restore_replays):
    env = make(env_id)
    space = space_of(env)
    rng = np.random.default_rng(0)
    s = assert_restore_replays(env, seed=3, warm=space.random_actions(rng, 7), actions=space.random_actions(rng, 50),
                               disturb_seed=99, disturb=space.random_actions(rng, 3),
                               to_env=(lambda a: a.item()) if space.discrete else (lambda a: a))
    assert s.dtype == np.float64 and s.ndim == 1
    if env_id == "Reacher-v5":  # the target lives in qpos: a restored state restores the target
        env.reset(seed=123)
        set_state(env, s, 7)
        np.testing.assert_array_equal(env.unwrapped.data.qpos[-2:], s[2:4])
