from dataclasses import replace

import numpy as np
import pytest
import torch

from alice_il.algorithms import bc
from alice_il.algorithms.api import NoConfig, TrainInputs
from alice_il.algorithms.bc import BCConfig, train_bc
from alice_il.algorithms.fit import FitConfig, split_by_trajectory
from alice_il.data import collect_demos, rollout
from alice_il.envs import make, space_of
from alice_il.metrics import evaluate
from alice_il.policies import PolicyConfig
from alice_il.types import flatten

SPACE = space_of(make("CartPole-v1"))


def _demos(expert, seeds, n=6, max_steps=100):
    return [rollout("CartPole-v1", expert, n, seed=1000 * (s + 1), max_steps=max_steps) for s in seeds]


def _bc(demos, learner, seeds):
    return bc.train(TrainInputs.from_demos(demos, "CartPole-v1", bc=learner, seeds=seeds), NoConfig())


def test_seed_batched_training_matches_separate_runs(pd_expert):
    seeds = [0, 1, 2]
    demos = _demos(pd_expert, seeds)
    cfg = BCConfig(policy=PolicyConfig(hidden=(16,)), fit=FitConfig(steps=300, eval_every=100, batch_size=32))
    together = _bc(demos, cfg, seeds)
    obs = np.random.default_rng(0).normal(size=(64, 4)).astype(np.float32)
    for i, s in enumerate(seeds):
        alone = _bc([demos[i]], cfg, [s])
        a = together.policies[i].outputs(obs, np.zeros((64, 0)))
        b = alone.policies[0].outputs(obs, np.zeros((64, 0)))
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
        assert together.members[i].info["best_val"] == pytest.approx(alone.members[0].info["best_val"], rel=1e-4, nan_ok=True)


def test_validation_split_holds_out_whole_trajectories():
    traj = np.repeat(np.arange(10), 5)
    tr, va = split_by_trajectory(traj, seed=3, val_fraction=0.2)
    assert len(set(traj[tr]) & set(traj[va])) == 0 and len(set(traj[va])) == 2
    assert len(tr) + len(va) == 50


def test_bc_reaches_expert_level_on_cartpole():
    from alice_il.experts import load_expert

    expert = load_expert(None, "CartPole-v1")
    seeds = [0, 1, 2]
    demos = [collect_demos("CartPole-v1", expert, 25, seed=1_000_000 * (s + 1)) for s in seeds]
    cfg = BCConfig(fit=FitConfig(steps=10_000))
    res = _bc(demos, cfg, seeds)
    rets = [evaluate(p, "CartPole-v1", n_episodes=20, seed=77 + s, space=SPACE).return_mean for s, p in zip(seeds, res.policies)]
    assert np.mean(rets) >= 475, rets


def test_bad_policy_config_is_rejected():
    with pytest.raises(ValueError, match="does not fit a discrete"):
        PolicyConfig(head="gaussian").resolved(SPACE)
    with pytest.raises(ValueError, match="out of range"):
        PolicyConfig(hide=(9,)).resolved(SPACE)


def test_warm_start_is_kept_when_training_only_makes_validation_worse(pd_expert):
    from alice_il.algorithms.bc import build_pool
    from alice_il.algorithms.fit import fit_policies

    demos = _demos(pd_expert, [0])
    cfg = BCConfig(policy=PolicyConfig(hidden=(16,)), fit=FitConfig(steps=400, eval_every=100, batch_size=32))
    first = _bc(demos, cfg, [0]).policies
    pool = build_pool(demos, [0], cfg.policy.resolved(SPACE), SPACE, 0.2)
    wild = FitConfig(steps=200, eval_every=100, batch_size=32, lr=50.0)  # diverges
    res = fit_policies(pool.X, pool.Y, pool.train_idx, pool.val_idx, [0], cfg.policy, SPACE, wild, init=first, progress=False)
    assert res.members[0].info["best_step"] == 0
    obs = np.random.default_rng(0).normal(size=(32, 4)).astype(np.float32)
    np.testing.assert_array_equal(res.policies[0].act(obs, np.zeros((32, 0)), None), first[0].act(obs, np.zeros((32, 0)), None))


def test_fast_adamw_matches_torch_adamw():
    """The fit loop's optimizer gives the same parameters as torch's fused AdamW, step for step."""
    from alice_il.algorithms.fit import FastAdamW

    torch.manual_seed(0)
    a = [torch.randn(3, 8, 4, requires_grad=True), torch.randn(3, 8, 1, requires_grad=True)]
    b = [p.detach().clone().requires_grad_(True) for p in a]
    ref = torch.optim.AdamW(a, lr=1e-2, weight_decay=0.1, fused=True)
    fast = FastAdamW(b, lr=1e-2, weight_decay=0.1)
    x = torch.randn(3, 4, 5)
    for _ in range(20):
        for ps, opt in ((a, ref), (b, fast)):
            opt.zero_grad()
            (torch.baddbmm(ps[1], ps[0], x).tanh() ** 2).sum().backward()
            opt.step()
    for p, q in zip(a, b):
        assert torch.equal(p, q)


def test_fast_adamw_falls_back_to_the_public_api_without_the_private_kernel():
    """Without ``torch._fused_adamw_`` the optimizer uses ``torch.optim.adamw.adamw``: same maths."""
    from alice_il.algorithms.fit import FastAdamW

    torch.manual_seed(0)
    a = [torch.randn(3, 8, 4, requires_grad=True), torch.randn(3, 8, 1, requires_grad=True)]
    b = [p.detach().clone().requires_grad_(True) for p in a]
    ref = torch.optim.AdamW(a, lr=1e-2, weight_decay=0.1, foreach=False)
    slow = FastAdamW(b, lr=1e-2, weight_decay=0.1, use_kernel=False)
    assert slow.kernel is None
    x = torch.randn(3, 4, 5)
    for _ in range(20):
        for ps, opt in ((a, ref), (b, slow)):
            opt.zero_grad()
            (torch.baddbmm(ps[1], ps[0], x).tanh() ** 2).sum().backward()
            opt.step()
    for p, q in zip(a, b):
        torch.testing.assert_close(p, q, rtol=1e-6, atol=1e-7)


def test_input_scaling_options(pd_expert):
    """standardize="none": the policy records mean 0 / std 1 and acts on the raw features;
    "global": per-feature means, one shared scale (the RMS of the features' stds); "feature": per feature."""
    demos = _demos(pd_expert, [0])
    fit = FitConfig(steps=200, eval_every=100, batch_size=32)
    pol = {k: _bc(demos, BCConfig(policy=PolicyConfig(hidden=(16,)), fit=replace(fit, standardize=k)), [0]).policies[0]
           for k in ("feature", "global", "none")}
    raw, per, glob = pol["none"], pol["feature"], pol["global"]
    np.testing.assert_array_equal(raw.mean, np.zeros(4, np.float32))
    np.testing.assert_array_equal(raw.std, np.ones(4, np.float32))
    obs_rows = flatten(demos[0]).obs
    np.testing.assert_allclose(per.mean, obs_rows.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(per.std, obs_rows.std(0), rtol=1e-5)
    np.testing.assert_array_equal(glob.mean, per.mean)
    np.testing.assert_allclose(glob.std, np.full(4, np.sqrt(np.mean(obs_rows.std(0).astype(np.float64) ** 2))), rtol=1e-5)
    # the raw policy's outputs are its network applied to the observation itself
    obs = np.random.default_rng(0).normal(size=(8, 4)).astype(np.float32)
    torch.testing.assert_close(raw.outputs(obs, np.zeros((8, 0))), raw.model(torch.from_numpy(obs)[None])[0])


def _info(res, key):
    return [m.info[key] for m in res.members]


def test_final_checkpoint_returns_the_last_step(pd_expert):
    """(The batched fit behind ``bc.train``, ``train_bc``, whose members' info says which step each
    member returned.) checkpoint="final" returns the last step's weights, which best-val returns only when the last
    validation is the best; with a diverging lr best-val keeps an early step and final does not."""
    demos = _demos(pd_expert, [0, 1])
    base = BCConfig(policy=PolicyConfig(hidden=(16,)), fit=FitConfig(steps=300, eval_every=100, batch_size=32), val_fraction=0.2)
    final = train_bc(demos, SPACE, replace(base, fit=replace(base.fit, checkpoint="final")), [0, 1], progress=False)
    once = train_bc(demos, SPACE, replace(base, fit=replace(base.fit, eval_every=300)), [0, 1], progress=False)  # one validation, at the end
    obs = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)
    for a, b in zip(final.policies, once.policies):
        torch.testing.assert_close(a.outputs(obs, np.zeros((16, 0))), b.outputs(obs, np.zeros((16, 0))))
    assert _info(final, "best_step") == [300, 300]
    np.testing.assert_allclose(_info(final, "best_val"), _info(once, "best_val"), rtol=1e-6)  # the returned weights' validation loss
    wild = replace(base, fit=replace(base.fit, lr=50.0, steps=400))  # diverges after the first checks
    kept = train_bc(demos, SPACE, wild, [0, 1], progress=False)
    last = train_bc(demos, SPACE, replace(wild, fit=replace(wild.fit, checkpoint="final")), [0, 1], progress=False)
    assert _info(last, "best_step") == [400, 400] and np.all(np.array(_info(kept, "best_val")) <= _info(last, "best_val"))


def test_fit_options_are_checked():
    from alice_il.types import ConfigError

    with pytest.raises(ConfigError, match="checkpoint must be one of 'best-val', 'final'"):
        FitConfig(checkpoint="best")
    with pytest.raises(ConfigError, match="standardize must be one of 'feature', 'global', 'none'"):
        FitConfig(standardize=True)  # type: ignore[arg-type]


def test_run_config_passes_the_fit_options_through():
    """RunConfig.standardize / checkpoint reach the BC fit (strictly parsed, range-checked)."""
    from alice_il.experiments import runner
    from alice_il.experiments.config import ConfigError, RunConfig, from_dict

    cfg = from_dict(RunConfig, {"standardize": "none", "checkpoint": "final", "val_fraction": 0.0}, where="run")
    if hasattr(runner, "bc_config"):  # the runner's learner settings (module function or Context method)
        bc = runner.bc_config(cfg)
    else:
        bc = runner.Context(cfg, {}, SPACE, None, [], [0], False, None).bc_config()
    assert (bc.fit.standardize, bc.fit.checkpoint, bc.val_fraction) == ("none", "final", 0.0)
    with pytest.raises(ConfigError, match="run.checkpoint must be one of"):
        from_dict(RunConfig, {"checkpoint": "last"}, where="run")
    with pytest.raises(ConfigError, match="run.standardize must be one of"):
        from_dict(RunConfig, {"standardize": "no"}, where="run")
    with pytest.raises(ConfigError, match="run.standardize must be a string"):
        from_dict(RunConfig, {"standardize": False}, where="run")
