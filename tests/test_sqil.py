"""SQIL: the soft Bellman loss, the demonstration rows and their half of every minibatch, no
expert queries, the learner's view, batch-independent rows, and it learns CartPole."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch
from gymnasium import spaces

from alice_il.algorithms.api import TrainInputs, resolve
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.sqil import SqilConfig, demo_transitions
from alice_il.algorithms.sqil_nets import DemoMixBuffer, soft_bellman_loss, soft_value
from alice_il.data import collect_demos
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig, from_dict
from alice_il.experiments.presets import apply_preset
from alice_il.experiments.runner import is_timing, run_cell
from alice_il.policies import PolicyConfig
from alice_il.types import Policy, Trajectory

TINY = {"timesteps": 200, "learning_starts": 100, "batch_size": 32, "buffer_size": 1_000}
BASE = RunConfig(env="CartPole-v1", algo="sqil", demos=3, steps=100, eval_episodes=3, heldout=1, hidden=(16,),
                 params=TINY)


def results(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if not is_timing(k)}


def test_config_is_checked() -> None:
    spec = resolve("sqil")
    with pytest.raises(ConfigError, match=r"alpha .*0"):
        spec.parse({"alpha": 0.0}, BCConfig())
    with pytest.raises(ConfigError, match="timesteps"):
        spec.parse({"timesteps": 0}, BCConfig())
    with pytest.raises(ConfigError, match="gamma"):
        spec.parse({"gamma": 1.0}, BCConfig())
    assert spec.needs == {"demos"}
    assert spec.parse({}, BCConfig()) == SqilConfig()


def test_soft_bellman_loss_by_hand() -> None:
    q = torch.tensor([[1.0, 2.0], [0.5, -1.0]])
    nq = torch.tensor([[0.0, np.log(3.0)], [3.0, 3.0]])
    acts, r, d = torch.tensor([[1], [0]]), torch.tensor([[1.0], [0.0]]), torch.tensor([[0.0], [1.0]])
    # V(s'_0) = log(1 + 3) at α = 1; s'_1 is terminal
    target = torch.tensor([1.0 + 0.9 * np.log(4.0), 0.0])
    expected = ((torch.tensor([2.0, 0.5]) - target) ** 2).mean()
    torch.testing.assert_close(soft_bellman_loss(q, acts, r, d, nq, 0.9, 1.0), expected)
    # α → 0 is the hard max (Q-learning); α scales the log-sum-exp
    torch.testing.assert_close(soft_value(nq, 1e-4), nq.max(1).values + torch.tensor([0.0, 1e-4 * np.log(2.0)]))  # a tie adds α log 2
    torch.testing.assert_close(soft_value(nq, 2.0), 2.0 * torch.logsumexp(nq / 2.0, 1))


def _traj(n: int, terminated: bool, discrete: bool = True) -> Trajectory:
    rng = np.random.default_rng(n)
    obs = rng.normal(size=(n + 1, 4)).astype(np.float32)
    acts = rng.integers(2, size=n) if discrete else rng.uniform(-2, 2, size=(n, 1)).astype(np.float32)
    labels = 1 - acts if discrete else np.clip(acts * 2, -2, 2)
    return Trajectory(obs=obs, acts=acts, labels=labels, rews=np.ones(n, np.float32), terminated=terminated,
                      truncated=not terminated)


def test_demo_rows_pair_each_view_with_its_label_next_view_and_termination() -> None:
    space = space_of(make("CartPole-v1"))
    pcfg = PolicyConfig(hidden=(8,), history=1, hide=(1,)).resolved(space)
    demos = [_traj(3, terminated=True), _traj(2, terminated=False)]
    mean, std = np.zeros(5, np.float32), np.ones(5, np.float32)
    d = demo_transitions(demos, pcfg, space, mean, std)
    assert d.obs.shape == d.next_obs.shape == (5, 5) and d.acts.shape == (5, 1)
    assert d.dones.tolist() == [0, 0, 1, 0, 0]  # a truncated demonstration's last step bootstraps
    tr = demos[0]
    np.testing.assert_array_equal(d.obs[:3, :3], tr.obs[:3][:, [0, 2, 3]])
    np.testing.assert_array_equal(d.next_obs[:3, :3], tr.obs[1:][:, [0, 2, 3]])
    assert d.acts[:3, 0].tolist() == tr.labels.tolist()  # the expert's label, not the executed action
    # the next view shows the executed action just taken (as the env wrapper does); the view its previous one
    assert [int(np.argmax(v)) for v in d.next_obs[:3, 3:]] == tr.acts.tolist()
    assert [int(np.argmax(v)) for v in d.obs[:3, 3:]] == [0, *tr.acts[:2].tolist()]  # before the first: zeros, as reset shows


def test_continuous_labels_are_scaled_to_the_unit_box() -> None:
    space = space_of(make("Pendulum-v1"))  # actions in [-2, 2]
    pcfg = PolicyConfig(hidden=(8,)).resolved(space)
    demo = _traj(4, terminated=False, discrete=False)
    obs = np.c_[demo.obs[:, :3]]
    demo = Trajectory(obs=obs, acts=demo.acts, labels=demo.labels, rews=demo.rews, terminated=False, truncated=True)
    d = demo_transitions([demo], pcfg, space, np.zeros(3, np.float32), np.ones(3, np.float32))
    np.testing.assert_allclose(d.acts, demo.labels / 2, rtol=1e-6)


def test_every_minibatch_is_half_demonstrations_with_reward_one() -> None:
    space = space_of(make("CartPole-v1"))
    pcfg = PolicyConfig(hidden=(8,)).resolved(space)
    demo = demo_transitions([_traj(50, terminated=True)], pcfg, space, np.zeros(4, np.float32),
                            np.ones(4, np.float32))
    buf = DemoMixBuffer(100, spaces.Box(-np.inf, np.inf, (4,), np.float32), spaces.Discrete(2), device="cpu",
                         demo=demo)
    for i in range(10):
        o = np.full((1, 4), 100.0 + i, np.float32)
        buf.add(o, o + 1, np.array([[1]]), np.array([5.0]), np.array([False]), [{}])  # the env's reward is ignored
    s = buf.sample(9)
    assert s.rewards[:, 0].tolist() == [1.0] * 4 + [0.0] * 5
    assert (s.observations[:4] < 100).all() and (s.observations[4:] >= 100).all()
    demo_rows = {tuple(r) for r in demo.obs.tolist()}
    assert all(tuple(r) in demo_rows for r in s.observations[:4].tolist())
    assert s.actions.dtype == torch.int64 and s.actions[4:].flatten().tolist() == [1] * 5


def test_rows_alone_and_batched_are_identical_with_no_expert_queries() -> None:
    cfg = replace(BASE, hide=(1,), history=1, noise=0.3)
    batched = run_cell(cfg, [0, 1], progress=False)
    alone = run_cell(cfg, [1], progress=False)
    assert results(alone[0]) == results(batched[1])
    row = batched[0]
    assert row["expert_queries"] == 0 and row["env_steps"] == 200 and row["sqil_updates"] == 100
    assert row["sqil_demo_transitions"] > 0 and row["sqil_wall_s"] > 0 and row["history"] == 1


def test_returns_a_policy_on_the_learners_view_and_never_asks_the_expert(pd_expert: Any) -> None:
    demos = collect_demos("CartPole-v1", pd_expert, 3, seed=2, cache=False)
    bc = BCConfig(policy=PolicyConfig(hidden=(8,), hide=(1,)))
    task = TrainInputs.from_demos([demos], "CartPole-v1", bc=bc, seeds=[7], expert=pd_expert)
    spec = resolve("sqil")
    res = spec(task, spec.parse(TINY, bc))
    assert task.members[0].expert is not None and task.members[0].expert.queries == 0
    pol = res.policies[0]
    assert isinstance(pol, Policy) and pol.history == 0
    obs = np.stack([d.obs[0] for d in demos])
    acts = pol.act(obs, np.zeros((3, 0), np.int64), np.zeros(3, np.int64))
    assert acts.shape == (3,) and acts.dtype == np.int64 and set(acts.tolist()) <= {0, 1}
    obs2 = obs.copy()
    obs2[:, 1] += 100.0  # the hidden cart velocity cannot change the action
    np.testing.assert_array_equal(pol.act(obs2, np.zeros((3, 0), np.int64), np.zeros(3, np.int64)), acts)
    assert len(res.history) == 50 and res.history[-1]["step"] == 200 and all(h["seed"] == 7 for h in res.history)


def test_continuous_actions_train_sac_on_pendulum() -> None:
    env = make("Pendulum-v1")
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    traj_obs, acts = [obs], []
    for _ in range(30):
        a = rng.uniform(-2, 2, size=1).astype(np.float32)
        obs, *_ = env.step(a)
        traj_obs.append(obs)
        acts.append(a)
    a = np.array(acts)
    demo = Trajectory(obs=np.array(traj_obs), acts=a, labels=a, rews=np.zeros(30, np.float32), terminated=False,
                      truncated=True)
    bc = BCConfig(policy=PolicyConfig(hidden=(8,)))
    task = TrainInputs.from_demos([[demo]], "Pendulum-v1", bc=bc)
    spec = resolve("sqil")
    res = spec(task, spec.parse({**TINY, "timesteps": 120, "learning_starts": 60}, bc))
    assert res.members[0].info["env_steps"] == 120 and res.members[0].info["sqil_updates"] == 60
    out = res.policies[0].act(np.array(traj_obs[:5]), np.zeros((5, 0), np.float32))
    assert out.shape == (5, 1) and out.dtype == np.float32 and (np.abs(out) <= 2).all()


def test_continuous_rows_alone_and_batched_are_identical() -> None:
    cfg = RunConfig(env="Pendulum-v1", algo="sqil", demos=2, steps=100, eval_episodes=2, heldout=1, hidden=(16,),
                    max_steps=40, params={**TINY, "timesteps": 120, "learning_starts": 60})
    batched = run_cell(cfg, [0, 2], progress=False)
    alone = run_cell(cfg, [2], progress=False)
    assert results(alone[0]) == results(batched[1]) and batched[1]["env_steps"] == 120
    assert batched[0]["return_mean"] != batched[1]["return_mean"]


@pytest.mark.slow
def test_sqil_reaches_the_expert_on_cartpole_easy_at_the_default_budget() -> None:
    """cartpole/easy (25 demonstrations) at the defaults (30k env steps): seed 0 reaches 500
    (studies/sqil-budget: 500 at 30k, 119 at 100k); about 1.5 min on one core."""
    cfg = from_dict(RunConfig, apply_preset({"preset": "cartpole/easy", "algo": "sqil", "eval_episodes": 10}))
    row = run_cell(cfg, [0], progress=False)[0]
    assert row["return_mean"] >= 0.95 * row["expert_return_mean"] and row["expert_return_mean"] >= 475
    assert row["expert_queries"] == 0 and row["env_steps"] == 30_000


@pytest.mark.slow
def test_sqil_reaches_the_expert_on_reacher_at_10k_env_steps(reacher_cell: Any) -> None:
    """`easy-mujoco`'s Reacher-v5 cell (25 demonstrations, MLP (512, 512)), calibration seed 0, 20
    evaluation episodes, at a stated budget of 10k env steps: −7.28 against the expert's −3.75
    (random −42.9), a normalised score of 0.91, in about 8 CPU minutes. SQIL's roll-outs improve
    until about 7k env steps and then fall back: at its 30k default the same seed scores 0.72, at
    100k 0.73, and neither a fixed α of 0.01 nor 0.001 helps (studies/zq-reacher)."""
    row = run_cell(replace(reacher_cell, algo="sqil", params={"timesteps": 10_000}, eval_episodes=20), [0],
                   progress=False)[0]
    assert row["expert_queries"] == 0 and row["env_steps"] == 10_000
    assert row["normalized_score"] >= 0.9
