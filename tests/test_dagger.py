import numpy as np
import pytest

from alice_il.algorithms import bc, dagger
from alice_il.algorithms.api import NoConfig, TrainInputs
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.dagger import ConstantBeta, DaggerConfig, ExponentialBeta, LinearBeta, MixturePolicy
from alice_il.algorithms.fit import FitConfig
from alice_il.data import collect_demos, rollout
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig
from alice_il.metrics import evaluate
from alice_il.policies import PolicyConfig

SPACE = space_of(make("CartPole-v1"))


def _task(demos, expert, learner, seeds, max_steps=None):
    kw = {"max_episode_steps": max_steps} if max_steps else None
    return TrainInputs.from_demos(demos, "CartPole-v1", bc=learner, seeds=seeds, expert=expert, env_kwargs=kw)


def _queries(task):
    return np.array([m.expert.queries for m in task.members])


class Const:
    history = 0

    def __init__(self, a):
        self.a = a

    def act(self, obs, prev, t):
        return np.full(len(obs), self.a, dtype=np.int64)

    def label(self, obs):
        return self.act(obs, None, None)


def test_beta_schedules():
    assert [ConstantBeta(0.3)(i) for i in (1, 5)] == [0.3, 0.3]
    assert [LinearBeta(1.0, 5)(i) for i in range(1, 6)] == [1.0, 0.75, 0.5, 0.25, 0.0]
    assert [ExponentialBeta(1.0, 0.5)(i) for i in range(1, 4)] == [1.0, 0.5, 0.25]
    assert DaggerConfig(beta="linear", beta_start=0.8, rounds=3).schedule() == LinearBeta(0.8, 3)
    with pytest.raises(ValueError, match="unknown beta schedule"):
        DaggerConfig(beta="cosine").check()


@pytest.mark.parametrize("beta, frac", [(0.0, 0.0), (1.0, 1.0), (0.5, 0.5)])
def test_mixture_executes_the_expert_with_probability_beta(beta, frac):
    mix = MixturePolicy(Const(0), Const(1), beta, seed=0)
    a = np.concatenate([mix.act(np.zeros((100, 4)), np.zeros((100, 0)), np.zeros(100, dtype=np.int64)) for _ in range(20)])
    assert abs(a.mean() - frac) < 0.05


def test_dagger_labels_every_visited_state_and_counts_queries(pd_expert):
    seeds = [0, 1]
    demos = [rollout("CartPole-v1", pd_expert, 3, seed=10 * (s + 1), max_steps=60) for s in seeds]
    learner = BCConfig(policy=PolicyConfig(hidden=(16,)), fit=FitConfig(steps=100, eval_every=50))
    cfg = DaggerConfig(rounds=2, episodes=3, beta="constant", beta_start=0.3)
    task = _task(demos, pd_expert, learner, seeds, max_steps=60)
    res = dagger.train(task, cfg)
    visited = sum(h["charts/dataset_rows"] for h in res.history if h["round"] == 2) - sum(len(t) for d in demos for t in d)
    # one expert call per visited state: the mixture's expert action and the label are that one answer
    assert _queries(task).sum() == visited > 0
    assert [h["expert_queries"] for h in res.history if h["round"] == 2] == list(_queries(task))
    assert [h["beta"] for h in res.history] == [0.3, 0.3, 0.3, 0.3]
    again = dagger.train(_task(demos, pd_expert, learner, seeds, max_steps=60), cfg)
    obs = np.random.default_rng(0).normal(size=(32, 4)).astype(np.float32)
    np.testing.assert_array_equal(res.policies[0].act(obs, np.zeros((32, 0))), again.policies[0].act(obs, np.zeros((32, 0))))


def test_dagger_reaches_475_on_cartpole():
    from alice_il.experts import load_expert

    expert = load_expert(None, "CartPole-v1")
    demos = [collect_demos("CartPole-v1", expert, 1, seed=4242, record_states=False)]
    task = _task(demos, expert, BCConfig(fit=FitConfig(steps=1500, eval_every=500)), [0])
    res = dagger.train(task, DaggerConfig(rounds=2, episodes=3))
    ret = evaluate(res.policies[0], "CartPole-v1", n_episodes=20, seed=99, space=SPACE).return_mean
    assert ret >= 475, ret
    assert _queries(task)[0] > 0


def test_dagger_without_an_expert_is_refused_before_training(pd_expert):
    demos = [rollout("CartPole-v1", pd_expert, 1, seed=10, max_steps=20)]
    with pytest.raises(ConfigError, match="dagger needs the expert.*expert= to TrainInputs.from_demos"):
        dagger.train(_task(demos, None, BCConfig(), [0]), DaggerConfig())


@pytest.mark.slow
def test_dagger_beats_bc_on_the_goldilocks_task():
    """Cart velocity hidden, ε = 0.3 demonstrator: DAgger (10 rounds, β = 0) beats BC on average.

    (The issue's prototype reported DAgger 497; the 10-seed Goldilocks check measured 422 ± 36 for
    this configuration and 312 ± 66 for BC, so the test asserts the gap, not 475.)"""
    from alice_il.data import Noise
    from alice_il.experts import load_expert

    expert = load_expert(None, "CartPole-v1")
    seeds = [0, 1, 2]
    demos = [collect_demos("CartPole-v1", expert, 25, seed=1_000_000 * (s + 1), noise=Noise(eps=0.3)) for s in seeds]
    bc_cfg = BCConfig(policy=PolicyConfig(hide=(1,)), fit=FitConfig(steps=10_000))
    res = dagger.train(_task(demos, expert, bc_cfg, seeds), DaggerConfig(rounds=10, beta="constant", beta_start=0.0))
    cloned = bc.train(_task(demos, None, bc_cfg, seeds), NoConfig())

    def ret(p, s):
        return evaluate(p, "CartPole-v1", n_episodes=20, seed=99 + s, space=SPACE).return_mean

    r_dagger = [ret(p, s) for s, p in zip(seeds, res.policies)]
    r_bc = [ret(p, s) for s, p in zip(seeds, cloned.policies)]
    assert np.mean(r_dagger) > np.mean(r_bc), (r_dagger, r_bc)


def test_runner_rejects_unknown_dagger_params():
    from alice_il.experiments.runner import run_cell

    cfg = RunConfig(algo="dagger", demos=2, steps=10, eval_episodes=1, heldout=0, params={"round": 2},
                    expert="alice_il.experts.scripted:cartpole", max_steps=20)
    with pytest.raises(ConfigError, match="did you mean 'rounds'"):
        run_cell(cfg, [0], store=None, progress=False)


def test_select_mismatch_returns_the_iterate_that_disagreed_least_with_the_expert(pd_expert):
    """select="mismatch": every iterate (π̂ᴺ included) is rolled out; the returned one is the argmin of
    its own actions' disagreement with the labels on its round's states; "last" trains the same
    iterates and returns π̂ᴺ."""
    seeds = [0, 1]
    demos = [rollout("CartPole-v1", pd_expert, 2, seed=10 * (s + 1), max_steps=60) for s in seeds]
    base = dict(rounds=2, episodes=2, beta="constant", beta_start=0.0)
    learner = BCConfig(policy=PolicyConfig(hidden=(8,)), fit=FitConfig(steps=30, eval_every=10))
    last_task, sel_task = (_task(demos, pd_expert, learner, seeds, max_steps=60) for _ in range(2))
    last = dagger.train(last_task, DaggerConfig(**base))
    sel = dagger.train(sel_task, DaggerConfig(**base, select="mismatch"))
    assert [h["round"] for h in last.history] == [1, 1, 2, 2]
    assert [h["round"] for h in sel.history] == [1, 1, 2, 2, 3, 3]  # π̂ᴺ rolled out too, its queries counted
    assert (_queries(sel_task) > _queries(last_task)).all()
    obs = np.random.default_rng(0).normal(size=(64, 4)).astype(np.float32)
    for m, s in enumerate(seeds):
        scores = [h["charts/learner_disagreement"] for h in sel.history if h["seed"] == s]
        # β = 0: the learner acted on every state, so its disagreement is the rollout's mismatch
        assert scores == pytest.approx([h["charts/rollout_mismatch"] for h in sel.history if h["seed"] == s])
        pick = int(np.argmin(scores))
        assert sel.policies[m].info["selected_iterate"] == pick
        assert last.policies[m].info["selected_iterate"] == 2
        if pick == 2:
            np.testing.assert_array_equal(sel.policies[m].act(obs, np.zeros((64, 0))), last.policies[m].act(obs, np.zeros((64, 0))))
    with pytest.raises(ValueError, match="select"):
        DaggerConfig(select="best").check()


def test_progress_bars_stay_off_when_stderr_is_not_a_terminal(pd_expert, capsys):
    """progress=True on a non-TTY stderr (a log file, CI; pytest's capture): DAgger's bar, its
    fits' and its roll-outs' print nothing, so no \\r lands in a log."""
    demos = [rollout("CartPole-v1", pd_expert, 2, seed=10, max_steps=30)]
    learner = BCConfig(policy=PolicyConfig(hidden=(8,)), fit=FitConfig(steps=20, eval_every=10))
    task = TrainInputs.from_demos(demos, "CartPole-v1", bc=learner, expert=pd_expert, env_kwargs={"max_episode_steps": 30},
                                  progress=True)
    dagger.train(task, DaggerConfig(rounds=1, episodes=1))
    err = capsys.readouterr().err
    assert "\r" not in err and "dagger" not in err


def test_round_budget_proportional_retrains_steps_times_episodes_over_demos(pd_expert, monkeypatch):
    """round_budget = "proportional": each retrain runs ⌈bc.fit.steps · episodes / demos⌉ steps (at
    most bc.fit.steps); round_steps, when set, is the budget; "full" keeps bc.fit.steps."""
    assert DaggerConfig(round_budget="proportional").retrain_steps(10_000, 25) == 4000
    assert DaggerConfig(round_budget="proportional", episodes=3).retrain_steps(100, 7) == 43  # ⌈42.9⌉
    assert DaggerConfig(round_budget="proportional", episodes=50).retrain_steps(10_000, 25) == 10_000
    assert DaggerConfig().retrain_steps(10_000, 25) == 10_000
    assert DaggerConfig(round_steps=2000).retrain_steps(10_000, 25) == 2000
    steps = []
    from alice_il.algorithms import fit

    real = fit.fit_policies  # dagger imports it where it is called (torch-free config)
    monkeypatch.setattr(fit, "fit_policies", lambda *a, **k: steps.append(a[7].steps) or real(*a, **k))
    demos = [rollout("CartPole-v1", pd_expert, 4, seed=10 * (s + 1), max_steps=30) for s in (0, 1)]
    learner = BCConfig(policy=PolicyConfig(hidden=(8,)), fit=FitConfig(steps=40, eval_every=10))
    dagger.train(_task(demos, pd_expert, learner, [0, 1], max_steps=30),
                 DaggerConfig(rounds=2, episodes=1, round_budget="proportional"))
    assert steps == [40, 10, 10]  # the BC start, then 40 · 1 / 4 per round


def test_bad_round_budget_is_refused_in_one_line_naming_the_field_the_value_and_the_fix():
    from alice_il.experiments.runner import run_cell

    cfg = RunConfig(algo="dagger", demos=2, steps=10, eval_episodes=1, heldout=0, params={"round_budget": "half"},
                    expert="alice_il.experts.scripted:cartpole", max_steps=20)
    with pytest.raises(ConfigError, match=r"round_budget must be one of 'full', 'proportional'; got 'half'") as e:
        run_cell(cfg, [0], store=None, progress=False)
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="round_steps = 2000 and round_budget = 'proportional' both set .* set only one"):
        DaggerConfig(round_steps=2000, round_budget="proportional").check()
