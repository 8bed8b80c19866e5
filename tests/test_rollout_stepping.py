"""A roll-out steps the bare env under Gymnasium's pass-through wrappers; its trajectories are
those of stepping the wrapped env by hand."""

import gymnasium as gym
import numpy as np
import pytest

from alice_il.data import rollout
from alice_il.data.rollout import RandomPolicy, _fast_step
from alice_il.envs import get_state, make, space_of


def _replay(env_id: str, kwargs: dict, seed: int, acts: np.ndarray, discrete: bool):
    env = make(env_id, **kwargs)
    obs, rews, flags = [env.reset(seed=seed)[0]], [], (False, False)
    for t, a in enumerate(acts):
        assert not any(flags), f"the episode ended at step {t} by hand, later in the roll-out"
        o, r, term, trunc, _ = env.step(int(a) if discrete else a)
        obs.append(o)
        rews.append(r)
        flags = (bool(term), bool(trunc))
    return np.asarray(obs, dtype=np.float32), np.asarray(rews, dtype=np.float32), flags


@pytest.mark.parametrize(("env_id", "kwargs"), [("CartPole-v1", {"max_episode_steps": 30}), ("Pendulum-v1", {"max_episode_steps": 25}),
                                                ("alice_il/YellowLight-v0", {"horizon": 20})])
def test_rollout_equals_stepping_the_wrapped_env(env_id, kwargs):
    space = space_of(make(env_id))
    for call in range(2):  # the first steps of a new env go through the passive checker, later ones bypass it
        trajs = rollout(env_id, RandomPolicy(space, seed=call), 6, seed=10 * call, n_envs=3, env_kwargs=kwargs)
        for i, tr in enumerate(trajs):
            obs, rews, (term, trunc) = _replay(env_id, kwargs, 10 * call + i, tr.acts, space.discrete)
            np.testing.assert_array_equal(tr.obs, obs)
            np.testing.assert_array_equal(tr.rews, rews)
            assert (tr.terminated, tr.truncated) == (term, trunc and not term)


def test_time_limit_truncates_a_rolled_in_episode_at_the_horizon(pd_expert):
    first = rollout("CartPole-v1", pd_expert, 2, seed=0, record_states=True, env_kwargs={"max_episode_steps": 40})
    rollout("CartPole-v1", pd_expert, 2, seed=0, env_kwargs={"max_episode_steps": 40})  # passive checker done
    trajs = rollout("CartPole-v1", pd_expert, 2, seed=0, env_kwargs={"max_episode_steps": 40},
                    start=lambda i: (first[i].states[32], 32))
    assert [len(tr) for tr in trajs] == [8, 8] and all(tr.truncated and not tr.terminated for tr in trajs)
    np.testing.assert_array_equal(trajs[0].obs, first[0].obs[32:])


def test_fast_step_bypasses_only_the_pass_through_wrappers():
    env = make("CartPole-v1", max_episode_steps=30)
    env.reset(seed=0)
    step, limit = _fast_step(env)
    assert limit == 0 and step == env.step  # the passive checker has not checked a step yet
    env.step(0)
    step, limit = _fast_step(env)
    assert step == env.unwrapped.step and limit == 30
    other = gym.wrappers.TransformReward(env, lambda r: 2 * r)  # a wrapper that changes results
    assert _fast_step(other) == (other.step, 0)
    assert get_state(env).shape == (4,)
