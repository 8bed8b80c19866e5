"""The object API (``alice_il.learn``): ``make_algorithm(...).fit(demos)``, ``predict``, ``evaluate`` and
``collect_demos`` on env ids, Gymnasium env instances (wrapped too) and factories."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import alice_il
from alice_il.data import rollout, save_demos
from alice_il.experts import load_expert
from alice_il.types import ConfigError


def pd_action(obs: np.ndarray) -> int:
    """A scripted CartPole controller on one observation (the first four entries)."""
    return int(obs[2] * 10 + obs[3] * 2 + obs[0] * 0.5 + obs[1] * 1.0 > 0)


class WithBias(gym.ObservationWrapper):
    """A user's wrapper: a constant feature appended to CartPole's observation."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        low, high = env.observation_space.low, env.observation_space.high
        self.observation_space = gym.spaces.Box(np.append(low, 0.0).astype(np.float32), np.append(high, 2.0).astype(np.float32))

    def observation(self, obs: np.ndarray) -> np.ndarray:
        return np.append(obs, 1.0).astype(np.float32)


class Predictor:
    """An SB3-like model: ``predict`` on a batch."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.array([pd_action(o) for o in obs]), None


def test_bc_on_a_wrapped_env_instance_learns_and_predicts_like_sb3():
    env = gym.wrappers.TimeLimit(gym.make("CartPole-v1").unwrapped, max_episode_steps=500)
    expert = load_expert(None, "CartPole-v1")
    demos = alice_il.collect_demos(env, expert, 10)
    assert len(demos) == 10 and all(tr.states is not None for tr in demos)
    policy = alice_il.make_algorithm("bc", env, learner={"steps": 3_000}).fit(demos)
    obs, _ = gym.make("CartPole-v1").reset(seed=3)
    action, state = policy.predict(obs)
    assert state is None and int(action) in (0, 1) and np.ndim(action) == 0
    batch, _ = policy.predict(np.stack([obs, -obs]))
    assert batch.shape == (2,) and batch[0] == action
    mean, std = result = alice_il.evaluate(policy, env, n_episodes=10, expert=expert)
    assert mean >= 400, f"BC with 10 demonstrations and 3k steps returns {mean}"  # 500 on seeds 0-5
    assert std == result.return_std and 0 <= result.mismatch < 0.2
    assert env.unwrapped.state is None  # the user's instance itself is never reset or stepped: copies are


def test_dagger_on_an_observation_wrapper_instance_with_a_function_expert():
    env = WithBias(gym.make("CartPole-v1"))
    demos = alice_il.collect_demos(env, pd_action, 3)
    assert demos[0].obs.shape[1] == 5 and np.all(demos[0].obs[:, 4] == 1.0)
    algo = alice_il.make_algorithm("dagger", env, expert=pd_action, learner={"steps": 300}, rounds=1, episodes=2)
    policy = algo.fit(demos)
    assert algo.queries[0] > 0 and algo.policy is policy
    res = alice_il.evaluate(policy, env, n_episodes=2, expert=pd_action)
    assert res.returns.shape == (2,) and res.mismatch is not None
    with pytest.raises(ConfigError, match="wrapper WithBias may change observations"):
        alice_il.make_algorithm("alice", env)  # restoring a simulator state would show CartPole's own observation


def test_evaluate_takes_a_function_an_sb3_like_model_and_a_factory_alike():
    by_fn = alice_il.evaluate(pd_action, "CartPole-v1", n_episodes=3, seed=5)
    by_model = alice_il.evaluate(Predictor(), lambda: gym.make("CartPole-v1"), n_episodes=3, seed=5)
    by_instance = alice_il.evaluate(pd_action, gym.make("CartPole-v1"), n_episodes=3, seed=5)
    assert by_fn.returns.tolist() == by_model.returns.tolist() == by_instance.returns.tolist()
    assert by_fn.return_mean > 100  # the controller balances: a real roll-out, not a stub


def test_seeds_batch_underneath_and_a_demonstration_file_trains_the_same(tmp_path):
    sets = [alice_il.collect_demos("CartPole-v1", pd_action, 2, seed=s) for s in (0, 10)]
    batched = alice_il.make_algorithm("bc", "CartPole-v1", seeds=[0, 1], learner={"steps": 200})
    batched.fit(sets)
    assert [p.seed for p in batched.policies] == [0, 1]
    path = save_demos(tmp_path / "d.npz", sets[1])
    alone = alice_il.make_algorithm("bc", "CartPole-v1", seed=1, learner={"steps": 200}).fit(path)
    obs = np.concatenate([tr.obs for tr in sets[0]])
    zeros, t = np.zeros((len(obs), 0), dtype=np.int64), np.zeros(len(obs), dtype=np.int64)
    assert np.array_equal(batched.policies[1].act(obs, zeros, t), alone.act(obs, zeros, t))


def test_predict_threads_the_state_of_a_history_policy():
    demos = alice_il.collect_demos("CartPole-v1", pd_action, 2)
    policy = alice_il.make_algorithm("bc-h", "CartPole-v1", learner={"steps": 200}).fit(demos)
    assert policy.history == 1
    (tr,) = rollout("CartPole-v1", policy, 1, seed=4)
    state, acts = None, []
    for i, obs in enumerate(tr.obs[:-1]):
        action, state = policy.predict(obs, state, episode_start=np.array([i == 0]))
        acts.append(int(action))
    assert acts == tr.acts.tolist()  # the same actions as the library's own roll-out


@pytest.mark.parametrize("call, match", [
    (lambda: alice_il.make_algorithm("dagger", "CartPole-v1", expert=pd_action, roundz=2), "roundz.*did you mean 'rounds'"),
    (lambda: alice_il.make_algorithm("bc", "CartPole-v1", steps=10), r"steps is a learner setting.*learner=\{'steps': 10\}"),
    (lambda: alice_il.make_algorithm("bc", "CartPole-v1", learner={"stepz": 10}), "stepz.*did you mean 'steps'"),
    (lambda: alice_il.make_algorithm("bc", "CartPole-v1", learner={"lr": float("nan")}), "learner.lr must be a finite number > 0"),
    (lambda: alice_il.make_algorithm("dagger", "CartPole-v1"), "dagger queries the expert: pass expert="),
    (lambda: alice_il.make_algorithm("bc", "CartPole-v1", seeds=[1, 1]), "seeds must be distinct"),
    (lambda: alice_il.make_algorithm("bc", 42), "env must be a Gymnasium env id, a gymnasium.Env instance"),
    (lambda: alice_il.make_algorithm("bc", gym.make("CartPole-v1").unwrapped), "no time limit.*TimeLimit"),
    (lambda: alice_il.evaluate(pd_action, "CartPole-v1", n_episodes=0), "n_episodes must be an integer >= 1"),
])
def test_bad_input_is_one_line_naming_the_field(call, match):
    with pytest.raises(ConfigError, match=match) as e:
        call()
    assert "\n" not in str(e.value)


def test_an_env_that_cannot_be_copied_names_the_factory_instead():
    env = gym.make("CartPole-v1")
    env.unwrapped.lock = __import__("threading").Lock()  # e.g. a renderer's handle
    with pytest.raises(ConfigError, match="cannot copy.*pass a function that makes the env"):
        alice_il.make_algorithm("bc", env)


def test_import_alice_il_stays_cheap():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", "import sys, alice_il; print(sorted({'torch', 'gymnasium'} & set(sys.modules)))"],
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    assert callable(alice_il.make_algorithm) and callable(alice_il.evaluate)


def test_a_policy_evaluated_on_another_kind_of_env_is_refused_in_one_line():
    demos = alice_il.collect_demos("CartPole-v1", pd_action, 2)
    policy = alice_il.make_algorithm("bc", "CartPole-v1", learner={"steps": 50}).fit(demos)
    with pytest.raises(ConfigError, match=r"fitted on observations \(4,\).*env has \(3,\)"):
        alice_il.evaluate(policy, "Pendulum-v1")
