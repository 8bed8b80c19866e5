"""GAIL: the learner's view, no env reward and no expert queries, it learns CartPole, and rows
are batch-independent."""

from __future__ import annotations

import tempfile
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from alice_il.algorithms.api import Member, TrainInputs, resolve
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.gail import GailConfig
from alice_il.algorithms.gail_nets import view_env
from alice_il.data import collect_demos
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig
from alice_il.experiments.runner import is_timing, run_cell
from alice_il.policies import PolicyConfig
from alice_il.types import Policy

TINY = {"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2, "disc_steps": 2, "disc_batch": 32}
BASE = RunConfig(env="CartPole-v1", algo="gail", demos=3, steps=100, eval_episodes=3, heldout=1, hidden=(16,),
                 params=TINY)


def results(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if not is_timing(k)}


def test_config_is_checked() -> None:
    spec = resolve("gail")
    with pytest.raises(ConfigError, match="reward must be one of"):
        spec.parse({"reward": "airl"}, BCConfig())
    with pytest.raises(ConfigError, match="timesteps"):
        spec.parse({"timesteps": 0}, BCConfig())
    assert spec.needs == {"demos"}
    assert spec.parse({}, BCConfig()) == GailConfig()


def test_view_env_drops_hidden_indices_appends_history_and_zeroes_the_reward() -> None:
    space = space_of(make("CartPole-v1"))
    pcfg = PolicyConfig(hidden=(16,), history=1, hide=(1,)).resolved(space)
    task: Any = type("T", (), {"env_id": "CartPole-v1", "env_kwargs": {}})()
    env = view_env(task, pcfg, np.zeros(5, np.float32), np.ones(5, np.float32))
    obs, _ = env.reset(seed=3)
    raw, _ = make("CartPole-v1").reset(seed=3)
    assert obs.shape == (5,)  # 3 visible observation entries + one-hot previous action
    np.testing.assert_allclose(obs[:3], raw[[0, 2, 3]])
    for a in (1, 0, 1):
        obs, r, term, trunc, info = env.step(a)
        assert r == 0.0
        assert obs[3:].tolist() == [float(a == 0), float(a == 1)]


def _same_step(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    """Two VecEnv step returns are equal: observations, rewards, dones, and every info entry but
    the wall time of Monitor's episode record."""
    def untimed(info: dict[str, Any]) -> dict[str, Any]:
        return {k: ({**v, "t": None} if k == "episode" else v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in info.items()}

    return (all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3]))
            and [untimed(i) for i in a[3]] == [untimed(i) for i in b[3]])


@pytest.mark.parametrize("env_id, hide, history", [("CartPole-v1", (1,), 1), ("Pendulum-v1", (), 0)])
def test_rollout_vec_env_steps_as_sb3s_dummy_vec_env(env_id: str, hide: tuple[int, ...], history: int) -> None:
    """GAIL's vectorised env (no per-step deep copies) returns what SB3's ``DummyVecEnv`` returns,
    through episode ends (terminal observations, Monitor's episode infos) and resets."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from alice_il.algorithms.gail_nets import RolloutVecEnv

    space = space_of(make(env_id))
    pcfg = PolicyConfig(hidden=(16,), history=history, hide=hide).resolved(space)
    task: Any = type("T", (), {"env_id": env_id, "env_kwargs": {"max_episode_steps": 7}})()
    dim = space.obs_shape[0] - len(hide) + history * space.n_actions
    mean, std = np.full(dim, 0.1, np.float32), np.full(dim, 2.0, np.float32)
    envs = [cls([lambda: view_env(task, pcfg, mean, std) for _ in range(3)]) for cls in (DummyVecEnv, RolloutVecEnv)]
    for venv in envs:
        venv.seed(5)
    assert all(np.array_equal(x, y) for x, y in zip(*(venv.reset() for venv in envs)))
    rng = np.random.default_rng(0)
    done = 0
    for _ in range(20):
        acts = (rng.integers(space.n_actions, size=3) if space.discrete
                else rng.uniform(-2, 2, size=(3, space.n_actions)).astype(np.float32))
        old, new = (venv.step(acts.copy()) for venv in envs)
        assert _same_step(old, new)
        done += int(old[2].sum())
    assert done >= 6  # episodes of 7 steps: every env ended twice


def test_distribution_checks_are_restored() -> None:
    import torch

    from alice_il.algorithms.gail_nets import no_distribution_checks

    before = torch.distributions.Distribution._validate_args
    with no_distribution_checks():
        assert torch.distributions.Distribution._validate_args is False
    assert torch.distributions.Distribution._validate_args is before


def test_rows_alone_and_batched_are_identical() -> None:
    cfg = replace(BASE, hide=(1,), noise=0.3)
    batched = run_cell(cfg, [0, 1], progress=False)
    alone = run_cell(cfg, [1], progress=False)
    assert results(alone[0]) == results(batched[1])
    assert batched[0]["return_mean"] != batched[1]["return_mean"] or batched[0]["gail_disc_policy_acc"] != \
        batched[1]["gail_disc_policy_acc"]  # the two members are seeded differently


def test_history_view_and_cost_fields() -> None:
    row = run_cell(replace(BASE, history=1, algo="gail"), [0], progress=False)[0]
    assert row["expert_queries"] == 0
    assert row["env_steps"] == 256 and row["gail_iterations"] == 2 and row["gail_wall_s"] > 0
    assert row["heldout_error"] is not None and row["history"] == 1


def test_gail_learns_cartpole() -> None:
    """20k env steps (about 10 s): far above random (≈ 20), from 10 demonstrations, no expert queries."""
    cfg = RunConfig(env="CartPole-v1", algo="gail", demos=10, steps=100, eval_episodes=10, heldout=1,
                    params={"timesteps": 20_480})
    row = run_cell(cfg, [0], progress=False)[0]
    assert row["return_mean"] > 200 > 5 * row["random_return_mean"]
    assert row["expert_queries"] == 0 and row["env_steps"] == 20_480


def test_returns_a_policy_on_the_learners_view(pd_expert: Any, tmp_path: Any, monkeypatch: Any) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3's default logger would make SB3-* folders
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    space = space_of(make("CartPole-v1"))
    demos = collect_demos("CartPole-v1", pd_expert, 3, seed=2, cache=False)
    bc = BCConfig(policy=PolicyConfig(hidden=(8,), hide=(1,)))
    task = TrainInputs("CartPole-v1", {}, space, (Member(7, demos),), bc)
    spec = resolve("gail")
    res = spec(task, spec.parse(TINY, bc))
    pol = res.policies[0]
    assert isinstance(pol, Policy) and pol.history == 0
    obs = np.stack([d.obs[0] for d in demos])
    acts = pol.act(obs, np.zeros((3, 0), np.int64), np.zeros(3, np.int64))
    assert acts.shape == (3,) and acts.dtype == np.int64 and set(acts.tolist()) <= {0, 1}
    obs2 = obs.copy()
    obs2[:, 1] += 100.0  # the hidden cart velocity cannot change the action
    np.testing.assert_array_equal(pol.act(obs2, np.zeros((3, 0), np.int64), np.zeros(3, np.int64)), acts)
    assert [h["iteration"] for h in res.history] == [1, 2] and all(h["seed"] == 7 for h in res.history)
    assert not list(tmp_path.glob("SB3-*"))  # PPO's logger writes nothing


@pytest.mark.slow
def test_gail_reaches_the_expert_on_masked_cartpole() -> None:
    """The default budget (100k env steps, ≈ 1 min a seed here) with the cart velocity hidden, ε = 0.3."""
    cfg = RunConfig(env="CartPole-v1", algo="gail", hide=(1,), noise=0.3, demos=25, steps=100, eval_episodes=20,
                    heldout=5)
    rows = run_cell(cfg, [0, 1], progress=False)
    assert np.mean([r["return_mean"] for r in rows]) >= 475
