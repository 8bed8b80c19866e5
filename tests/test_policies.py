import numpy as np
import torch

from alice_il.envs import make, space_of
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig, decode, load_policy, save_policy


def _policy(env_id, **kw):
    space = space_of(make(env_id))
    cfg = PolicyConfig(**kw).resolved(space)
    from alice_il.policies import feature_dim, out_dim

    model = EnsembleMLP([feature_dim(cfg, space), *cfg.hidden, out_dim(cfg, space)], 1, seeds=[3])
    f = feature_dim(cfg, space)
    return LearnerPolicy(cfg, space, np.zeros(f, np.float32), np.ones(f, np.float32), model), space


def test_ensemble_member_equals_lone_model():
    ens = EnsembleMLP([4, 16, 2], 3, seeds=[0, 1, 2])
    lone = EnsembleMLP([4, 16, 2], 1, seeds=[1])
    x = torch.randn(5, 4)
    torch.testing.assert_close(ens(x.expand(3, 5, 4))[1], lone(x[None])[0])


def test_policy_save_load_round_trip(tmp_path):
    pol, space = _policy("CartPole-v1", hidden=(8,), history=1, hide=(1,))
    obs = np.random.default_rng(0).normal(size=(10, 4)).astype(np.float32)
    prev = np.random.default_rng(1).integers(2, size=(10, 1))
    save_policy(pol, tmp_path / "p")
    back = load_policy(tmp_path / "p")
    assert back.cfg == pol.cfg
    np.testing.assert_array_equal(back.act(obs, prev, None), pol.act(obs, prev, None))
    assert (tmp_path / "p" / "policy.safetensors").exists()


def test_continuous_heads_respect_bounds():
    for head in ("deterministic", "gaussian"):
        pol, space = _policy("Pendulum-v1", hidden=(8,), head=head)
        obs = np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32) * 100
        a = pol.act(obs, np.zeros((100, 0, 1)), None)
        assert a.shape == (100, 1) and np.all(a >= space.low) and np.all(a <= space.high)
    out = torch.full((1, 1, 2), 50.0)
    cfg = PolicyConfig(head="gaussian").resolved(space)
    mean, log_std = decode(out, cfg, space)
    assert float(mean.max()) <= 2.0 and float(log_std.max()) <= 2.0


def test_time_indexed_policy_acts_per_step_and_round_trips(tmp_path):
    from alice_il.policies.nonstationary import TimeIndexedPolicy, load_time_indexed, save_time_indexed

    pols = [_policy("CartPole-v1", hidden=(8,))[0] for _ in range(3)]
    for i, p in enumerate(pols):  # make the members differ
        with torch.no_grad():
            p.model.biases[-1][:] = torch.tensor([[float(i % 2)], [float(1 - i % 2)]])
            p.model.weights[-1].zero_()
    ti = TimeIndexedPolicy.from_policies(pols)
    obs = np.zeros((4, 4), np.float32)
    t = np.array([0, 1, 2, 7])
    assert ti.act(obs, np.zeros((4, 0)), t).tolist() == [1, 0, 1, 1]
    back = load_time_indexed(save_time_indexed(ti, tmp_path / "ti"))
    assert back.act(obs, np.zeros((4, 0)), t).tolist() == [1, 0, 1, 1]


def test_numpy_act_follows_in_place_training_and_a_new_model():
    # act() keeps NumPy views of the weights between calls: an optimiser's in-place update and a
    # swapped model must both show in the next actions, exactly as the torch forward computes them
    pol, space = _policy("Pendulum-v1", hidden=(8,))
    obs = np.random.default_rng(0).normal(size=(16, 3)).astype(np.float32)
    prev = np.zeros((16, 0))
    before = pol.act(obs, prev, None)
    opt = torch.optim.SGD(pol.model.parameters(), lr=0.5)
    pol.model(torch.from_numpy(obs)[None]).sum().backward()
    opt.step()
    after = pol.act(obs, prev, None)
    assert not np.array_equal(after, before)
    fresh, _ = _policy("Pendulum-v1", hidden=(8,))
    with torch.no_grad():
        for p, q in zip(fresh.model.parameters(), pol.model.parameters()):
            p.copy_(q)
    np.testing.assert_array_equal(fresh.act(obs, prev, None), after)
    pol.model = EnsembleMLP(pol.model.sizes, 1, seeds=[3])
    np.testing.assert_array_equal(pol.act(obs, prev, None), before)
