"""IQ-Learn: the inverse soft-Q loss on tiny tensors, the expert transitions, offline means no env
and no expert, online counts its env steps, the policy reads the learner's view, rows are
batch-independent; slow: it reaches the expert on cartpole/easy and on Reacher-v5 offline (hopper/easy: a known miss)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch

from alice_il.algorithms import gail_nets
from alice_il.algorithms.api import Member, TrainInputs, resolve
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.iq_learn import IQLearnConfig, expert_transitions, unit_actions
from alice_il.algorithms.iq_learn_nets import iq_loss, soft_value
from alice_il.data import collect_demos
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig, from_dict
from alice_il.experiments.presets import apply_preset
from alice_il.experiments.runner import is_timing, run_cell
from alice_il.policies import PolicyConfig
from alice_il.types import Policy

TINY = {"updates": 40, "batch_size": 32}
BASE = RunConfig(env="CartPole-v1", algo="iq-learn", demos=3, steps=100, eval_episodes=3, heldout=1, hidden=(16,),
                 params=TINY)


def results(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if not is_timing(k)}


def test_config_is_checked() -> None:
    spec = resolve("iq-learn")
    assert spec.needs == {"demos"}
    assert spec.parse({}, BCConfig()) == IQLearnConfig()
    for bad, field in (({"updates": 0}, "updates"), ({"temperature": 0.0}, "temperature"),
                       ({"online_steps": -1}, "online_steps"), ({"gamma": 1.0}, "gamma"),
                       ({"chi_alpha": 0}, "chi_alpha"), ({"target": "soft"}, "target")):
        with pytest.raises(ConfigError, match=field) as e:
            spec.parse(bad, BCConfig())
        assert "\n" not in str(e.value) and "got" in str(e.value)
    with pytest.raises(ConfigError, match="updates"):  # an unknown key names the nearest one
        spec.parse({"update": 10}, BCConfig())


def test_soft_value_and_the_loss_by_hand() -> None:
    q_all = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    np.testing.assert_allclose(soft_value(q_all, 1.0).numpy(), np.log(np.exp([1.0, 0.0]) + np.exp([2.0, 0.0])), rtol=1e-6)
    assert abs(float(soft_value(q_all, 1e-3)[0]) - 2.0) < 1e-2  # α → 0: the max
    q, v, nv = torch.tensor([1.0, 2.0, 0.5]), torch.tensor([1.5, 2.5, 1.0]), torch.tensor([1.0, 1.0, 2.0])
    done, expert = torch.tensor([0.0, 1.0, 0.0]), torch.tensor([True, True, False])
    loss, info = iq_loss(q, v, nv, done, expert, gamma=0.5, chi_alpha=0.25)
    y = np.array([0.5, 0.0, 1.0])  # (1 − done) γ V(s')
    r = np.array([1.0, 2.0, 0.5]) - y
    want = -r[:2].mean() + (np.array([1.5, 2.5, 1.0]) - y).mean() + (r[:2] ** 2).mean() / (4 * 0.25)
    assert float(loss) == pytest.approx(want, rel=1e-6)
    assert info["charts/expert_reward"] == pytest.approx(r[:2].mean(), rel=1e-6)
    # the gradient: −1/n_expert plus the χ² term's 2 r / (4 chi_alpha n_expert) on the expert's rows; the
    # agent's row enters through the value term only (V and V(s') are inputs here), so its Q gets none
    qq = q.clone().requires_grad_(True)
    iq_loss(qq, v, nv, done, expert, 0.5, 0.25)[0].backward()
    assert qq.grad is not None
    np.testing.assert_allclose(qq.grad.numpy(), np.r_[-0.5 + 2 * r[:2] / (4 * 0.25 * 2), 0.0], rtol=1e-6)


def test_the_target_critic_is_polyak_except_for_discrete_actions_online() -> None:
    """"auto" is the authors' setting per action type: soft-Q (discrete) online reads V(s') from the
    critic itself, everything else from the Polyak target; explicit choices override it."""
    offline, online = IQLearnConfig(), IQLearnConfig(online_steps=100)
    assert offline.uses_target(discrete=True) and offline.uses_target(discrete=False)
    assert not online.uses_target(discrete=True) and online.uses_target(discrete=False)
    assert not replace(offline, target="critic").uses_target(discrete=False)
    assert replace(online, target="polyak").uses_target(discrete=True)


def test_without_a_target_critic_v_of_the_next_state_carries_the_gradient() -> None:
    from alice_il.algorithms.iq_learn_nets import Agent

    space = space_of(make("CartPole-v1"))
    pcfg = BCConfig().policy.resolved(space)
    b = {"obs": torch.zeros(4, 4), "next_obs": torch.ones(4, 4), "act": torch.tensor([0.0, 1.0, 0.0, 1.0]),
         "done": torch.zeros(4), "is_expert": torch.tensor([True, True, False, False])}
    grads = {}
    for target in ("polyak", "critic"):
        agent = Agent(4, pcfg, space, IQLearnConfig(target=target, online_steps=10), seed=0)
        assert (agent.q_target is None) == (target == "critic")
        agent.update(b)
        grads[target] = [p.grad.clone() for p in agent.q.parameters() if p.grad is not None]
    assert len(grads["critic"]) == len(grads["polyak"]) > 0  # the gradients of one step (still on the params)
    assert any(not torch.equal(a, c) for a, c in zip(grads["polyak"], grads["critic"]))


def test_expert_transitions_mark_termination_and_shift_the_history(pd_expert: Any) -> None:
    space = space_of(make("CartPole-v1"))
    demos = collect_demos("CartPole-v1", pd_expert, 2, seed=1, cache=False, env_kwargs={"max_episode_steps": 30})
    pcfg = PolicyConfig(hidden=(8,), history=1, hide=(1,)).resolved(space)
    data, mean, std = expert_transitions(Member(0, demos), pcfg, space)
    n = sum(len(d) for d in demos)
    assert data["obs"].shape == data["next_obs"].shape == (n, 5) and mean.shape == std.shape == (5,)
    ends = np.cumsum([len(d) for d in demos]) - 1
    assert data["done"].sum() == sum(d.terminated for d in demos) and set(np.flatnonzero(data["done"])) <= set(ends)
    raw = data["next_obs"] * std + mean  # the next view shows the action just taken
    np.testing.assert_allclose(raw[:, 3:], np.eye(2)[np.concatenate([d.acts for d in demos])], atol=1e-5)
    np.testing.assert_allclose(data["next_obs"][: len(demos[0]) - 1], data["obs"][1: len(demos[0])], atol=1e-6)
    assert data["act"].tolist() == np.concatenate([d.labels for d in demos]).astype(np.float32).tolist()


def test_unit_actions_map_the_bounds_inside_the_open_interval() -> None:
    space = space_of(make("Pendulum-v1"))
    np.testing.assert_allclose(unit_actions(np.array([[-2.0], [0.0], [2.0], [1.0]]), space)[:, 0],
                               [-0.999, 0.0, 0.999, 0.5])


def test_offline_steps_no_env_and_queries_no_expert(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_env(*a: Any, **k: Any) -> Any:
        raise AssertionError("offline IQ-Learn stepped the env")

    monkeypatch.setattr(gail_nets, "view_env", no_env)  # what the online collector would step
    row = run_cell(BASE, [0], progress=False)[0]
    assert row["expert_queries"] == 0 and row["env_steps"] == 0 and row["iq_mode"] == "offline"
    assert row["iq_updates"] == 40 and row["iq_wall_s"] > 0


def test_online_counts_its_env_steps_and_logs_history() -> None:
    cfg = replace(BASE, params={**TINY, "online_steps": 70}, history=1)
    row = run_cell(cfg, [0], progress=False)[0]
    assert row["env_steps"] == 70 and row["iq_mode"] == "online" and row["expert_queries"] == 0
    spec = resolve("iq-learn")
    bc = BCConfig(policy=PolicyConfig(hidden=(8,)))
    task = TrainInputs.from_demos([collect_demos("CartPole-v1", _pd(), 2, seed=0, cache=False)], "CartPole-v1",
                                  bc=bc, seeds=[5])
    res = spec(task, spec.parse({"updates": 20, "batch_size": 16, "online_steps": 40}, bc))
    steps = [h["time/env_steps"] for h in res.history]
    assert steps == sorted(steps) and steps[-1] == 40 and all(h["seed"] == 5 for h in res.history)
    assert [h["step"] for h in res.history][-1] == 20


def _pd() -> Any:
    from tests.conftest import PDCartPole

    e = PDCartPole()
    e.space = space_of(make("CartPole-v1"))  # type: ignore[attr-defined]
    return e


@pytest.mark.parametrize("env, hide", [("CartPole-v1", (1,)), ("Pendulum-v1", (2,))])
def test_returns_a_policy_on_the_learners_view(env: str, hide: tuple[int, ...]) -> None:
    space = space_of(make(env))
    from alice_il.experts import load_expert

    expert = _pd() if env == "CartPole-v1" else load_expert(None, env)
    demos = collect_demos(env, expert, 2, seed=2, cache=False, env_kwargs={"max_episode_steps": 40})
    bc = BCConfig(policy=PolicyConfig(hidden=(8,), hide=hide))
    spec = resolve("iq-learn")
    pol = spec(TrainInputs("CartPole-v1" if env == "CartPole-v1" else env, {}, space, (Member(7, demos),), bc),
               spec.parse(TINY, bc)).policies[0]
    assert isinstance(pol, Policy) and pol.history == 0
    obs = np.stack([d.obs[3] for d in demos])
    acts = pol.act(obs, np.zeros((2, 0), np.int64), np.zeros(2, np.int64))
    obs2 = obs.copy()
    obs2[:, hide[0]] += 100.0  # the hidden entry cannot change the action
    np.testing.assert_array_equal(pol.act(obs2, np.zeros((2, 0), np.int64), np.zeros(2, np.int64)), acts)
    if space.discrete:
        assert acts.dtype == np.int64 and set(acts.tolist()) <= {0, 1}
    else:
        assert acts.dtype == np.float32 and acts.shape == (2, 1) and np.all(np.abs(acts) <= 2.0)


def test_rows_alone_and_batched_are_identical() -> None:
    cfg = replace(BASE, hide=(1,), noise=0.3, params={**TINY, "online_steps": 50})
    batched = run_cell(cfg, [0, 1], progress=False)
    alone = run_cell(cfg, [1], progress=False)
    assert results(alone[0]) == results(batched[1])
    assert results(batched[0]) != results(batched[1])  # the members are seeded differently


def _preset(preset: str, **over: Any) -> RunConfig:
    return from_dict(RunConfig, apply_preset({"preset": preset, "algo": "iq-learn", **over}))


@pytest.mark.slow
def test_offline_iq_learn_reaches_the_expert_on_cartpole_easy() -> None:
    """The defaults, offline: the expert's 500 from the preset's demonstrations alone."""
    rows = run_cell(_preset("cartpole/easy", eval_episodes=10, heldout=2), [0, 1], progress=False)
    assert all(r["env_steps"] == 0 and r["expert_queries"] == 0 for r in rows)
    assert min(r["return_mean"] for r in rows) >= 475


@pytest.mark.slow
def test_online_iq_learn_reaches_the_expert_on_cartpole_easy_on_most_seeds() -> None:
    """The defaults online at 10,000 env steps (one per update), calibration seeds 0–5, 10 evaluation
    episodes: measured 500, 500, 500, 275.7, 374.4, 500 (mean 441.7), about 20 s a seed
    (studies/iq-learn-calibrate); the old objective (the χ² term on the agent's rows too, and a Polyak
    target) gave 437.1, 40.6, 43.9 on seeds 0–2. Offline reaches 500 on every seed: online mode is
    the weaker of the two here."""
    rows = run_cell(_preset("cartpole/easy", eval_episodes=10, heldout=2, params={"online_steps": 10_000}),
                    list(range(6)), progress=False)
    assert all(r["env_steps"] == 10_000 and r["expert_queries"] == 0 for r in rows)
    returns = [r["return_mean"] for r in rows]
    assert float(np.median(returns)) >= 475 and float(np.mean(returns)) >= 400


@pytest.mark.slow
def test_offline_iq_learn_reaches_the_expert_on_reacher(reacher_cell: Any) -> None:
    """The defaults, offline, on `easy-mujoco`'s Reacher-v5 cell (25 demonstrations, MLP (512, 512)),
    calibration seed 0, 20 evaluation episodes: measured −4.78 against the expert's −3.75 (random
    −42.9), a normalised score of 0.97, in about 8 CPU minutes (studies/zq-reacher)."""
    row = run_cell(replace(reacher_cell, algo="iq-learn", eval_episodes=20), [0], progress=False)[0]
    assert row["env_steps"] == 0 and row["expert_queries"] == 0
    assert row["normalized_score"] >= 0.9


@pytest.mark.slow
@pytest.mark.xfail(reason="a known miss: seed 0 returns 1451.8 against the expert's 3528 at the defaults "
                          "(studies/iq-learn-calibrate); about 9 CPU minutes; strict, so a pass fails until "
                          "the study and this mark are updated", strict=True)
def test_offline_iq_learn_reaches_the_expert_on_hopper_easy() -> None:
    """The defaults, offline, on the MuJoCo Easy preset: within 10% of the shipped expert."""
    row = run_cell(_preset("hopper/easy", eval_episodes=5, heldout=2), [0], progress=False)[0]
    assert row["env_steps"] == 0 and row["return_mean"] >= 0.9 * row["expert_return_mean"]
