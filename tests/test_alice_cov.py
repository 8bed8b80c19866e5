import inspect

import numpy as np
import pytest
import torch

from alice_il.algorithms.alice import alice_cov
from alice_il.algorithms.alice.alice_cov import ForwardConfig, IterativeConfig
from alice_il.algorithms.alice.losses import base, cov
from alice_il.algorithms.api import Member, TrainInputs
from alice_il.algorithms.bc import BCConfig, train_bc
from alice_il.algorithms.fit import FitConfig, fit_policies
from alice_il.data import collect_demos, rollout
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError, RunConfig
from alice_il.metrics import evaluate
from alice_il.policies import PolicyConfig
from alice_il.policies.nonstationary import TimeIndexedPolicy, load_time_indexed, save_time_indexed
from alice_il.types import DataError

SPACE = space_of(make("CartPole-v1"))
T = 40
KW = {"max_episode_steps": T}
SMALL = BCConfig(policy=PolicyConfig(hidden=(16,)), fit=FitConfig(steps=100, eval_every=50, batch_size=64), val_fraction=0.2)


def _task(demo_sets, env_id, space, seeds, env_kwargs=None, bc=None):
    """The contract's ``TrainInputs`` for these demonstrations (the learner settings come with each config)."""
    return TrainInputs(env_id, dict(env_kwargs or {}), space, tuple(Member(int(s), d) for s, d in zip(seeds, demo_sets)),
                       bc or BCConfig(), sim_state=True)


def infos(res):
    return [m.info for m in res.members]


def cov_iterative(demo_sets, env_id, space, cfg, seeds, *, env_kwargs=None, progress=False):
    return alice_cov.train(_task(demo_sets, env_id, space, seeds, env_kwargs, getattr(cfg, "bc", None)), cfg)


cov_forward = cov_iterative  # the config's class picks the schedule


class Counting:
    history = 0
    id = "counting"

    def __init__(self, expert):
        self.expert, self.n = expert, 0

    def label(self, obs):
        self.n += len(obs)
        return self.expert.label(obs)

    def act(self, obs, prev, t):
        return self.expert.label(obs)


def _demos(expert, seeds, n=5, record_states=True):
    return [rollout("CartPole-v1", expert, n, seed=100 * (s + 1), env_kwargs=KW, record_states=record_states) for s in seeds]


def test_cov_wraps_the_base_loss():
    pcfg = PolicyConfig().resolved(SPACE)
    out = torch.randn(3, 8, 2)
    y = torch.randint(0, 2, (3, 8))
    w = torch.rand(3, 8)
    b, c = base(pcfg, SPACE), cov(base(pcfg, SPACE))
    torch.testing.assert_close(c(out, y, None), b(out, y, None))
    torch.testing.assert_close(c(out, y, w), w * b(out, y, None))


def test_fit_with_cov_loss_and_unit_weights_is_bc(pd_expert):
    demos = _demos(pd_expert, [0])
    from alice_il.algorithms.bc import build_pool

    pcfg = SMALL.policy.resolved(SPACE)
    pool = build_pool(demos, [0], pcfg, SPACE, 0.2)
    a = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, [0], pcfg, SPACE, SMALL.fit, progress=False)
    b = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, [0], pcfg, SPACE, SMALL.fit, progress=False,
                     weights=np.ones((1, len(pool.X))), loss=cov(base(pcfg, SPACE)))
    x = pool.X[:20]
    torch.testing.assert_close(a.policies[0].outputs(x, np.zeros((20, 0))), b.policies[0].outputs(x, np.zeros((20, 0))))
    np.testing.assert_allclose([m.info["best_val"] for m in a.members], [m.info["best_val"] for m in b.members], rtol=1e-6)


@pytest.mark.parametrize("ratio_on", ["state", "obs"])
def test_iterative_runs_without_expert_queries(pd_expert, ratio_on):
    seeds = [0, 1]
    demos = _demos(pd_expert, seeds)
    cfg = IterativeConfig(iterations=2, episodes=3, ratio_on=ratio_on, bc=SMALL)
    res = cov_iterative(demos, "CartPole-v1", SPACE, cfg, seeds, env_kwargs=KW, progress=False)
    assert "expert" not in inspect.signature(alice_cov.train.train).parameters  # nothing to ask
    for info in infos(res):
        assert info["expert_queries"] == 0
        assert len(info["iterate_returns"]) == 3 and 0 <= info["selected_iterate"] <= 2
        assert 0 < info["ess_fraction"] <= 1 and info["max_weight"] <= 20 + 1e-6
    assert len(res.history) == 3 * len(seeds)


def test_iterative_selection_rules(pd_expert):
    demos = _demos(pd_expert, [0])
    kw = dict(iterations=2, episodes=2, bc=SMALL)
    by_ret = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(selection="return", **kw), [0], env_kwargs=KW, progress=False).members[0].info
    assert by_ret["selected_iterate"] == int(np.argmax(by_ret["iterate_returns"])) and by_ret["selected_is_best_return"]
    last = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(selection="last", **kw), [0], env_kwargs=KW, progress=False).members[0].info
    assert last["selected_iterate"] == 2
    val = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(selection="val-weighted", **kw), [0], env_kwargs=KW, progress=False).members[0].info
    assert val["selected_iterate"] == int(np.argmin(val["iterate_val_weighted"]))
    with pytest.raises(ValueError, match="selection"):
        IterativeConfig(selection="best").check()


def test_state_ratio_needs_recorded_states(pd_expert):
    demos = _demos(pd_expert, [0], record_states=False)
    with pytest.raises(DataError, match="record_states"):
        cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(iterations=1, episodes=2, bc=SMALL), [0], env_kwargs=KW, progress=False)


def test_forward_is_time_indexed_without_expert_queries_and_linear_cost(pd_expert, tmp_path):
    seeds = [0, 1]
    demos = _demos(pd_expert, seeds)
    cfg = ForwardConfig(episodes=4, window=2, block=10, steps_per_t=20, eval_every=10, bc=SMALL)
    res = cov_forward(demos, "CartPole-v1", SPACE, cfg, seeds, env_kwargs=KW, progress=False)
    for p, info in zip(res.policies, infos(res)):
        assert isinstance(p, TimeIndexedPolicy) and p.horizon == T
        assert info["expert_queries"] == 0 and info["horizon"] == T
        # each stage resumes from checkpoints: at most episodes × (2B + w) env steps per stage
        stages = -(-T // cfg.block)
        assert info["env_steps"] <= cfg.episodes * stages * (2 * cfg.block + cfg.window)
    ev = evaluate(res.policies[0], "CartPole-v1", n_episodes=3, seed=5, space=SPACE, expert=pd_expert, env_kwargs=KW)
    assert ev.mismatch is not None and ev.return_mean > 0
    p2 = load_time_indexed(save_time_indexed(res.policies[0], tmp_path / "fwd"))
    obs = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)
    t = np.arange(16) * 3
    np.testing.assert_array_equal(p2.act(obs, np.zeros((16, 0)), t), res.policies[0].act(obs, np.zeros((16, 0)), t))


def test_rollout_resumes_from_a_checkpoint_with_previous_actions(pd_expert):
    full = rollout("CartPole-v1", pd_expert, 1, seed=3, record_states=True, env_kwargs=KW)[0]

    class Spy:
        history = 2

        def __init__(self):
            self.prev = []

        def act(self, obs, prev, t):
            self.prev.append((prev.copy(), t.copy()))
            return pd_expert.label(obs)

    spy = Spy()
    k = 10
    prev = full.acts[:k][::-1][:2]
    part = rollout("CartPole-v1", spy, 1, seed=3, record_states=True, env_kwargs=KW,
                   start=lambda i: (full.states[k], k, prev))[0]
    np.testing.assert_allclose(part.obs, full.obs[k:], atol=1e-6)
    np.testing.assert_array_equal(spy.prev[0][0][0], prev)
    assert spy.prev[0][1][0] == k


def test_runner_adapter_params_are_strict():
    from alice_il.experiments.runner import run_cell

    base_cfg = dict(algo="alice-cov", demos=2, steps=10, eval_episodes=1, heldout=0, max_steps=20,
                    expert="alice_il.experts.scripted:cartpole")
    with pytest.raises(ConfigError, match="did you mean 'alpha'"):
        run_cell(RunConfig(**base_cfg, params={"alpah": 0.5}), [0], store=None, progress=False)
    with pytest.raises(ConfigError, match="variant"):
        run_cell(RunConfig(**base_cfg, params={"variant": "backward"}), [0], store=None, progress=False)
    with pytest.raises(ConfigError, match="did you mean 'window'"):
        run_cell(RunConfig(**base_cfg, params={"variant": "forward", "windw": 3}), [0], store=None, progress=False)
    with pytest.raises(ConfigError, match="ratio_on"):
        run_cell(RunConfig(**base_cfg, params={"ratio_on": "pixels"}), [0], store=None, progress=False)


def test_the_ratio_names_checked_without_torch_are_the_estimators():
    """``RatioConfig.check`` refuses a ratio name from ``ratio_config.RATIOS`` (no torch): those are
    ``density.ESTIMATORS``' names, each builds with its options, and a bad name is refused with
    ``make_estimator``'s message."""
    from alice_il.algorithms.alice.ratio_config import RATIOS, CovConfig
    from alice_il.density import ESTIMATORS, make_estimator

    assert sorted(RATIOS) == sorted(ESTIMATORS)
    for name in RATIOS:
        cfg = CovConfig(ratio=name)
        cfg.check()
        make_estimator(name, **cfg.estimator_options(0))
    with pytest.raises(ValueError, match="unknown ratio estimator 'kmm'; valid: logistic, mlp, rulsif"):
        CovConfig(ratio="kmm").check()


@pytest.mark.parametrize("variant", ["iterative", "forward"])
def test_runner_rows_carry_ess_and_zero_expert_queries(monkeypatch, variant):
    """Through the runner ALICE-Cov gets no expert at all (it declares no need for one)."""
    from dataclasses import replace

    from alice_il.algorithms import api
    from alice_il.experiments import runner

    api.load_builtin()
    original = api.REGISTRY["alice-cov"]
    seen = []

    def spied(task, cfg):
        seen.append([m.expert for m in task.members])
        return original.train(task, cfg)

    monkeypatch.setitem(api.REGISTRY, "alice-cov", replace(original, train=spied))
    params = {"variant": variant, "episodes": 2} | ({"iterations": 1} if variant == "iterative" else {"block": 15, "steps_per_t": 10})
    cfg = RunConfig(algo="alice-cov", demos=3, steps=100, eval_episodes=2, heldout=1, max_steps=30,
                    expert="alice_il.experts.scripted:cartpole", params=params)
    row = runner.run_cell(cfg, [0], store=None, progress=False)[0]
    assert seen == [[None]]
    assert row["expert_queries"] == 0 and row["ess"] > 0 and row["variant"] == variant


def _easy(n_demos=10):
    from alice_il.experts import load_expert

    expert = load_expert(None, "CartPole-v1")
    return expert, [collect_demos("CartPole-v1", expert, n_demos, seed=1_000_000)]


def test_iterative_matches_bc_on_the_easy_setting():
    """Easy (full observation, no noise): ALICE-Cov iterative ≥ BC's return − 5%."""
    _, demos = _easy()
    bc_cfg = BCConfig(fit=FitConfig(steps=2000), val_fraction=0.2)
    bc = train_bc(demos, SPACE, bc_cfg, [0], progress=False).policies[0]
    res = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(iterations=1, episodes=3, bc=bc_cfg),
                                    [0], progress=False)
    r_bc = evaluate(bc, "CartPole-v1", n_episodes=10, seed=7, space=SPACE).return_mean
    r = evaluate(res.policies[0], "CartPole-v1", n_episodes=10, seed=7, space=SPACE).return_mean
    assert res.members[0].info["expert_queries"] == 0
    assert r >= 0.95 * r_bc, (r, r_bc)


@pytest.mark.slow
def test_forward_matches_bc_on_the_easy_setting():
    """Easy: ALICE-Cov forward (500 per-step policies) ≥ BC's return − 5%."""
    _, demos = _easy()
    bc_cfg = BCConfig(fit=FitConfig(steps=5000), val_fraction=0.2)
    bc = train_bc(demos, SPACE, bc_cfg, [0], progress=False).policies[0]
    res = cov_forward(demos, "CartPole-v1", SPACE, ForwardConfig(bc=bc_cfg), [0], progress=False)
    r_bc = evaluate(bc, "CartPole-v1", n_episodes=20, seed=7, space=SPACE).return_mean
    r = evaluate(res.policies[0], "CartPole-v1", n_episodes=20, seed=7, space=SPACE).return_mean
    assert res.members[0].info["expert_queries"] == 0
    assert r >= 0.95 * r_bc, (r, r_bc)


def test_forward_keeps_its_policy_past_the_end_of_every_demonstration(pd_expert):
    """Acrobot-style: the expert's episodes end early (goal reached) while the learner's go on;
    steps with no expert sample keep the previous policy instead of failing to fit a ratio."""
    seeds = [0]
    short = [rollout("CartPole-v1", pd_expert, 5, seed=100, env_kwargs={"max_episode_steps": 12}, record_states=True)]
    cfg = ForwardConfig(episodes=4, window=2, block=10, steps_per_t=20, eval_every=10, horizon=T, bc=SMALL)
    res = cov_forward(short, "CartPole-v1", SPACE, cfg, seeds, env_kwargs=KW, progress=False)
    assert res.policies[0].horizon == T and res.members[0].info["expert_queries"] == 0


GRID_KW = dict(iterations=2, episodes=3, bc=SMALL)


def _same_actions(p, q):
    obs = np.random.default_rng(0).normal(size=(32, 4)).astype(np.float32)
    np.testing.assert_array_equal(p.act(obs, np.zeros((32, 0)), None), q.act(obs, np.zeros((32, 0)), None))


def test_alpha_grid_candidates_are_the_single_alpha_runs(pd_expert):
    """Each candidate of the grid is bit for bit the run with that alpha alone (same BC start,
    roll-out and ratio seeds); the seed returns the candidate with the lowest criterion, the
    held-out loss weighted by r̂**alpha_eval of the candidate's own roll-outs."""
    seeds = [0, 1]
    demos = _demos(pd_expert, seeds)
    grid = (0.0, 0.5, 1.0)
    res = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(alpha_grid=grid, **GRID_KW), seeds,
                                    env_kwargs=KW, progress=False)
    single = {a: cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(alpha=a, **GRID_KW), seeds,
                                           env_kwargs=KW, progress=False) for a in grid}
    for m, info in enumerate(infos(res)):
        assert info["alpha_candidates"] == list(grid) and info["expert_queries"] == 0
        for k, a in enumerate(grid):
            s = single[a].members[m].info
            assert info["alpha_iterates"][k] == s["selected_iterate"]
            assert info["alpha_returns"][k] == s["iterate_returns"][s["selected_iterate"]]
            _same_actions(res.members[m].also_evaluate[f"alpha_{a:g}"], single[a].policies[m])
        # alpha_eval = 1: the criterion is what the alpha = 1 run scores its own iterates with
        s1 = single[1.0].members[m].info
        assert info["alpha_criteria"][2] == s1["iterate_val_weighted"][s1["selected_iterate"]]
        k = int(np.argmin(info["alpha_criteria"]))
        assert info["alpha_selected"] == info["alpha"] == grid[k]
        chosen = single[grid[k]].members[m].info
        assert info["iterate_returns"] == chosen["iterate_returns"] and info["ess"] == chosen["ess"]
        _same_actions(res.policies[m], single[grid[k]].policies[m])
        best = int(np.argmax(info["alpha_returns"]))
        assert info["alpha_best_return"] == grid[best]
        assert info["alpha_selected_is_best_return"] == (info["alpha_returns"][k] == info["alpha_returns"][best])
        assert info["env_steps"] == sum(single[a].members[m].info["env_steps"] for a in grid)
    assert {h["alpha"] for h in res.history} == set(grid) and len(res.history) == 3 * len(grid) * len(seeds)


def test_refits_from_scratch_with_uniform_weights_are_the_bc_start(pd_expert):
    """warm_start = False: each refit is a fresh fit of the aggregated loss from the BC start's
    initialisation, so with α = 0 (uniform weights) every iterate is the BC start bit for bit —
    the α = 0 candidate is BC, as in the paper — while α = 1 still changes the policy."""
    seeds = [0, 1]
    demos = _demos(pd_expert, seeds)
    cfg = IterativeConfig(alpha_grid=(0.0, 1.0), warm_start=False, **GRID_KW)
    res = cov_iterative(demos, "CartPole-v1", SPACE, cfg, seeds, env_kwargs=KW, progress=False)
    start = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(alpha=0.0, iterations=0, episodes=3,
                                      bc=SMALL), seeds, env_kwargs=KW, progress=False)
    for m in range(len(seeds)):
        _same_actions(res.members[m].also_evaluate["alpha_0"], start.policies[m])
    alone = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(alpha=0.0, warm_start=False, **GRID_KW),
                                      seeds, env_kwargs=KW, progress=False)
    for info in infos(alone):  # every iterate is the same policy: the same held-out loss at iterates 0, 1, 2
        assert len(info["iterate_val"]) == 3 and len(set(info["iterate_val"])) == 1
    warm = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(alpha_grid=(0.0, 1.0), **GRID_KW), seeds,
                                     env_kwargs=KW, progress=False)
    assert any(i["alpha_iterates"] != j["alpha_iterates"] or i["alpha_returns"] != j["alpha_returns"]
               for i, j in zip(infos(res), infos(warm)))


def test_the_coverage_gate_returns_the_bc_start_where_the_demonstrations_cover_nothing(pd_expert):
    """Demonstrations that are one path repeated (the Hard construction) leave the learner's own
    states uncovered: with min_coverage the seed returns the BC start (iterate 0, α = 0) and says
    so; without it, the usual selection runs. Ordinary demonstrations cover the BC start's states."""
    seeds = [0, 1]
    one_path = [[rollout("CartPole-v1", pd_expert, 1, seed=7, env_kwargs=KW, record_states=True)[0]] * 5 for _ in seeds]
    kw = dict(alpha_grid=(0.0, 1.0), **GRID_KW)
    gated = cov_iterative(one_path, "CartPole-v1", SPACE, IterativeConfig(min_coverage=0.5, **kw), seeds,
                                      env_kwargs=KW, progress=False)
    free = cov_iterative(one_path, "CartPole-v1", SPACE, IterativeConfig(**kw), seeds, env_kwargs=KW,
                                     progress=False)
    start = cov_iterative(one_path, "CartPole-v1", SPACE, IterativeConfig(alpha=0.0, iterations=0, episodes=3,
                                      bc=SMALL), seeds, env_kwargs=KW, progress=False)
    for m, info in enumerate(infos(gated)):
        assert info["coverage"] < 0.5 and info["coverage_gate"] is True
        assert info["selected_iterate"] == 0 and info["alpha_selected"] == 0.0
        _same_actions(gated.policies[m], start.policies[m])
        assert free.members[m].info["coverage_gate"] is False and free.members[m].info["coverage"] == info["coverage"]
    covered = cov_iterative(_demos(pd_expert, seeds), "CartPole-v1", SPACE, IterativeConfig(min_coverage=0.5, **kw),
                                        seeds, env_kwargs=KW, progress=False)
    assert all(i["coverage"] > 0.5 and not i["coverage_gate"] for i in infos(covered)), [i["coverage"] for i in infos(covered)]
    with pytest.raises(ValueError, match="min_coverage"):
        IterativeConfig(min_coverage=1.5).check()


def test_refit_all_makes_the_bc_start_the_library_bc_and_refits_iterates_on_every_row(pd_expert):
    """refit_all: the held-out trajectories choose (α, iterate) only. Where the gate (or the choice)
    returns the BC start, the seed's policy is the library's BC on all its demonstrations, bit for
    bit; a chosen iterate i ≥ 1 is fitted again on every row, so it differs from the 80% iterate
    while the choice itself (criteria, α, iterate) is unchanged. It needs warm_start = False."""
    from dataclasses import replace

    seeds = [0, 1]
    one_path = [[rollout("CartPole-v1", pd_expert, 1, seed=7, env_kwargs=KW, record_states=True)[0]] * 5 for _ in seeds]
    kw = dict(alpha_grid=(0.0, 1.0), warm_start=False, **GRID_KW)
    gated = cov_iterative(one_path, "CartPole-v1", SPACE, IterativeConfig(min_coverage=0.5, refit_all=True, **kw),
                                      seeds, env_kwargs=KW, progress=False)
    bc = train_bc(one_path, SPACE, replace(SMALL, val_fraction=0.0), seeds, progress=False)
    for m, info in enumerate(infos(gated)):
        assert info["coverage_gate"] is True and info["refit_all"] is True
        _same_actions(gated.policies[m], bc.policies[m])
    demos = _demos(pd_expert, seeds)
    grid = dict(alpha_grid=(0.0, 1.0), warm_start=False, iterations=2, episodes=3, bc=SMALL)
    picked = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(**grid), seeds, env_kwargs=KW,
                                       progress=False)
    full = cov_iterative(demos, "CartPole-v1", SPACE, IterativeConfig(refit_all=True, **grid), seeds,
                                     env_kwargs=KW, progress=False)
    obs = np.random.default_rng(0).normal(size=(256, 4)).astype(np.float32)
    for m in range(len(seeds)):
        same = ("alpha_criteria", "alpha_selected", "selected_iterate", "iterate_returns")
        assert {k: picked.members[m].info[k] for k in same} == {k: full.members[m].info[k] for k in same}
        logits = [p.model(torch.from_numpy((obs - p.mean) / p.std)[None])[0] for p in (picked.policies[m], full.policies[m])]
        assert not torch.equal(*logits)  # one more fit, on the held-out trajectories too
    with pytest.raises(ValueError, match="warm_start"):
        IterativeConfig(refit_all=True).check()


def test_alpha_grid_return_rule_and_checks(pd_expert):
    demos = _demos(pd_expert, [0])
    cfg = IterativeConfig(alpha_grid=(0.0, 1.0), alpha_selection="return", **GRID_KW)
    info = cov_iterative(demos, "CartPole-v1", SPACE, cfg, [0], env_kwargs=KW, progress=False).members[0].info
    assert info["alpha_selected"] == info["alpha_best_return"] and info["alpha_selected_is_best_return"]
    assert info["alpha_selection"] == "return"
    for bad in [(0.5, 1.0), (0.0,), (0.0, 1.0, 0.5), (0.0, 0.0, 1.0), (0.0, float("inf")), (0.0, float("nan"))]:
        with pytest.raises(ValueError, match="alpha_grid"):
            IterativeConfig(alpha_grid=bad).check()
    with pytest.raises(ValueError, match="exclude each other"):
        IterativeConfig(alpha=0.5, alpha_grid=(0.0, 1.0)).check()
    with pytest.raises(ValueError, match="alpha_selection"):
        IterativeConfig(alpha_grid=(0.0, 1.0), alpha_selection="val").check()
    with pytest.raises(ValueError, match="alpha_eval"):
        IterativeConfig(alpha_eval=-1.0).check()


def test_runner_alpha_grid_rows_evaluate_every_candidate():
    """Through the runner: each candidate is evaluated on the row's own evaluation episodes
    (``alpha_<a>_return`` / ``_mismatch``), the selected one equal to the row's return; the
    forward variant has no alpha_grid (its strict params refuse it)."""
    from dataclasses import replace

    from alice_il.experiments import runner

    cfg = RunConfig(algo="alice-cov", demos=3, steps=100, eval_episodes=2, heldout=1, max_steps=30, hidden=(16,),
                    expert="alice_il.experts.scripted:cartpole",
                    params={"iterations": 1, "episodes": 2, "alpha_grid": [0.0, 0.25, 1.0]})
    row = runner.run_cell(cfg, [0], store=None, progress=False)[0]
    assert row["expert_queries"] == 0 and row["alpha_candidates"] == [0.0, 0.25, 1.0]
    for a in ("0", "0.25", "1"):
        assert f"alpha_{a}_return" in row and f"alpha_{a}_mismatch" in row
    assert row[f"alpha_{row['alpha_selected']:g}_return"] == row["return_mean"]
    with pytest.raises(ConfigError, match="alpha_grid"):
        runner.run_cell(replace(cfg, params={"variant": "forward", "alpha_grid": [0.0, 1.0]}), [0], store=None,
                        progress=False)


#: alice's iterative candidate as alice-cov params: α by validation, refits from scratch, the gate, the refit on everything
ITERATIVE_CANDIDATE = {"alpha_grid": [0.0, 0.5, 1.0], "warm_start": False, "min_coverage": 0.5, "refit_all": True}


def test_alices_iterative_candidate_is_alice_cov_with_alpha_by_validation():
    """``alice``'s iterative candidate is ALICE-Cov iterative with α ∈ {0, 0.5, 1} picked per seed by
    the query-free criterion, refits from scratch, the coverage gate at 0.5 and the choice refitted
    on all demonstrations: a seed that keeps it has the same row, field for field, as alice-cov
    with those params."""
    from dataclasses import replace

    from alice_il.algorithms.alice.alice import AliceConfig
    from alice_il.experiments import runner

    assert AliceConfig().iterative() == IterativeConfig(alpha_grid=(0.0, 0.5, 1.0), warm_start=False, min_coverage=0.5,
                                                        refit_all=True)
    cfg = RunConfig(algo="alice", demos=3, steps=100, eval_episodes=2, heldout=1, max_steps=30, hidden=(16,),
                    expert="alice_il.experts.scripted:cartpole",
                    params={"iterations": 1, "episodes": 2, "forward_options": {"episodes": 2, "steps_per_t": 5}})
    row = runner.run_cell(cfg, [0, 1], store=None, progress=False)
    ref = runner.run_cell(replace(cfg, algo="alice-cov", params={"iterations": 1, "episodes": 2, **ITERATIVE_CANDIDATE}),
                          [0, 1], store=None, progress=False)
    same = ("alpha_selected", "alpha_criteria", "alpha_returns", "expert_queries", "coverage", "coverage_gate", "refit_all")
    for a, b in zip(row, ref):
        assert a["algo"] == "alice" and a["alpha_candidates"] == [0.0, 0.5, 1.0] and a["expert_queries"] == 0
        assert {k: a[k] for k in same} == {k: b[k] for k in same}
        if a["candidate"] == "iterative":
            assert (a["return_mean"], a["mismatch"]) == (b["return_mean"], b["mismatch"])


def test_alice_trains_no_forward_candidate_where_the_coverage_gate_fired():
    """On Hard demonstrations (one start path) the gate returns the BC start on every seed, so the
    forward candidate, which could never win there, is not trained: the rows equal its iterative
    candidate's, simulator steps included, and carry no candidate scores."""
    from dataclasses import replace

    from alice_il.experiments import runner

    cfg = RunConfig(algo="alice", demos=4, steps=200, eval_episodes=3, heldout=1, max_steps=30, hidden=(16,),
                    demo_start_scale=0.0, expert="alice_il.experts.scripted:cartpole",
                    params={"iterations": 1, "episodes": 3, "forward_options": {"episodes": 3, "steps_per_t": 5}})
    seeds = [0, 1]
    with_fwd = runner.run_cell(cfg, seeds, store=None, progress=False)
    without = runner.run_cell(replace(cfg, algo="alice-cov", params={"iterations": 1, "episodes": 3, **ITERATIVE_CANDIDATE}),
                              seeds, store=None, progress=False)
    for a, b in zip(with_fwd, without):
        assert a["coverage_gate"] is True and a["candidate"] == "iterative", a["coverage"]
        assert "forward_score" not in a and "forward_return" not in a
        assert (a["return_mean"], a["mismatch"], a["env_steps"]) == (b["return_mean"], b["mismatch"], b["env_steps"])


def test_alice_forward_candidate_replaces_only_the_seeds_it_wins(pd_expert):
    """The forward candidate: every seed's row records both candidates' scores; a seed the iterative
    choice keeps is its iterative candidate's row bit for bit, a seed the forward policy wins (its
    roll-outs' (state, t / T) rows better covered: ``coverage_t``) returns a time-indexed policy;
    bad forward options fail before any work. The scripted expert's demonstrations all last the
    30-step horizon, so ``coverage_h`` is ``coverage_t`` scaled by the share of those steps the
    candidate's roll-outs stayed alive."""
    from dataclasses import replace

    from alice_il.experiments import runner

    cfg = RunConfig(algo="alice-cov", demos=4, steps=200, eval_episodes=3, heldout=1, max_steps=30, hidden=(16,),
                    expert="alice_il.experts.scripted:cartpole",
                    params={"iterations": 1, "episodes": 3, **ITERATIVE_CANDIDATE})
    alice = replace(cfg, algo="alice", params={"iterations": 1, "episodes": 3,
                                               "forward_options": {"episodes": 3, "steps_per_t": 5}})
    seeds = [0, 1, 2, 3]
    iterative = runner.run_cell(cfg, seeds, store=None, progress=False)
    both = runner.run_cell(alice, seeds, store=None, progress=False)
    for a, b in zip(iterative, both):
        assert b["candidate"] in ("iterative", "forward") and b["expert_queries"] == 0
        if b["coverage_gate"]:  # a gated seed trains no forward candidate (the next test)
            assert b["candidate"] == "iterative" and "forward_score" not in b
            continue
        assert {"loss", "error", "loss_t", "error_t", "coverage", "coverage_t", "coverage_h", "steps",
                "rollout_return"} == set(b["forward_score"])
        assert "forward_return" in b
        for score in (b["forward_score"], b["iterative_score"]):
            assert 1 <= score["steps"] <= 30
            assert score["coverage_h"] == pytest.approx(score["coverage_t"] * score["steps"] / 30)
        assert b["candidate_criterion"] == "coverage_t"
        f, i = b["forward_score"]["coverage_t"], b["iterative_score"]["coverage_t"]
        assert (f > i and not b["coverage_gate"]) == (b["candidate"] == "forward")
        if b["candidate"] == "iterative":
            assert (a["return_mean"], a["mismatch"], a["alpha_selected"]) == (b["return_mean"], b["mismatch"],
                                                                               b["alpha_selected"])
        else:
            assert b["variant"] == "forward"
    with pytest.raises(ConfigError, match="forward_options"):
        runner.run_cell(replace(alice, params={**alice.params, "forward_options": {"windw": 2}}), [0], store=None,
                        progress=False)
