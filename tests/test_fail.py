"""ALICE-FAIL / ALICE-Cov-FAIL: the MMD adversary, next states through the simulator, the losses."""

import numpy as np
import pytest
import torch

from alice_il.algorithms.alice import alice_cov_fail, alice_fail
from alice_il.algorithms.alice.alice_cov_fail import CovFAILConfig
from alice_il.algorithms.alice.alice_fail import FAILConfig
from alice_il.algorithms.alice.fail_fit import fit_fail, pad
from alice_il.algorithms.alice.fail_loss import (
    Pooled,
    Rows,
    _payoff,
    embed,
    kernel_next,
    per_state_payoff,
    pooled_payoff,
)
from alice_il.algorithms.alice.fail_score import (
    expert_embeddings,
    next_pairs,
    onpolicy_mmd2,
    onpolicy_mmd2_bootstrap,
)
from alice_il.algorithms.alice.fail_seed import choose_iterate, gaussian_head
from alice_il.algorithms.alice.mmd import (
    make_feature_map,
    median_heuristic,
    mmd2_unbiased,
    payoff_scale,
    rbf_mmd2_gaussians,
    witness,
)
from alice_il.algorithms.alice.nextstate import OneStep
from alice_il.algorithms.api import Member, TrainInputs
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.fit import FitConfig
from alice_il.data import RandomPolicy, rollout
from alice_il.envs import make, set_state, space_of
from alice_il.experiments.config import ConfigError, RunConfig, from_dict
from alice_il.policies import EnsembleMLP, PolicyConfig
from alice_il.types import DataError, Trajectory, flatten

CARTPOLE = "CartPole-v1"


def _task(demo_sets, env_id, space, seeds, env_kwargs=None, bc=None):
    """The contract's ``TrainInputs`` for these demonstrations (the learner settings come with each config)."""
    return TrainInputs(env_id, dict(env_kwargs or {}), space, tuple(Member(int(s), d) for s, d in zip(seeds, demo_sets)),
                       bc or BCConfig(), sim_state=True)


def fail(demo_sets, env_id, space, cfg, seeds, *, env_kwargs=None, progress=False):
    return alice_fail.train(_task(demo_sets, env_id, space, seeds, env_kwargs, getattr(cfg, "bc", None)), cfg)


def cov_fail(demo_sets, env_id, space, cfg, seeds, *, env_kwargs=None, progress=False):
    return alice_cov_fail.train(_task(demo_sets, env_id, space, seeds, env_kwargs, getattr(cfg, "bc", None)), cfg)


class _PD:
    """The scripted CartPole controller as a Policy."""

    history = 0

    def act(self, obs, prev, t):
        from alice_il.experts.scripted import cartpole

        return cartpole(obs)


@pytest.fixture(scope="module")
def demos():
    return rollout(CARTPOLE, _PD(), 4, seed=11, record_states=True, max_steps=120)


@pytest.fixture(scope="module")
def space():
    return space_of(make(CARTPOLE))


# --- the adversary ---------------------------------------------------------------------------


def test_rff_mmd_matches_closed_form_gaussian_mmd():
    rng = np.random.default_rng(0)
    mu1, cov1 = np.zeros(2), np.eye(2)
    mu2, cov2 = np.array([1.0, 0.5]), np.diag([1.5, 0.5])
    sigma = 1.5
    exact = rbf_mmd2_gaussians(mu1, cov1, mu2, cov2, sigma)
    n = 4000
    x = rng.multivariate_normal(mu1, cov1, n).astype(np.float32)
    y = rng.multivariate_normal(mu2, cov2, n).astype(np.float32)
    fmap = make_feature_map([x], [0], n_features=4096, bandwidth=sigma, standardize=False)
    est = float(mmd2_unbiased(fmap(torch.from_numpy(x)[None])[0], fmap(torch.from_numpy(y)[None])[0]))
    assert exact > 0.05
    assert est == pytest.approx(exact, rel=0.1)
    # the closed form itself against a linear-time Monte Carlo estimate with the exact kernel
    m = 200_000
    a, a2 = rng.multivariate_normal(mu1, cov1, m), rng.multivariate_normal(mu1, cov1, m)
    b, b2 = rng.multivariate_normal(mu2, cov2, m), rng.multivariate_normal(mu2, cov2, m)
    k = lambda p, q: np.exp(-((p - q) ** 2).sum(1) / (2 * sigma**2)).mean()  # noqa: E731
    assert k(a, a2) + k(b, b2) - 2 * k(a, b) == pytest.approx(exact, rel=0.05)
    # identical distributions: ≈ 0
    same = float(mmd2_unbiased(fmap(torch.from_numpy(x[: n // 2])[None])[0], fmap(torch.from_numpy(x[n // 2 :])[None])[0]))
    assert abs(same) < 0.01 * exact + 2e-3


def test_median_heuristic_and_feature_map_shapes():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((500, 3)) * 2.0
    # median distance of N(0, 4 I_3) pairs is about 2 * sqrt(2 * 3) * 0.94
    assert 3.5 < median_heuristic(x, rng) < 5.5
    fm = make_feature_map([x, x + 1], [0, 1], n_features=64)
    out = fm(torch.randn(2, 7, 5, 3))
    assert out.shape == (2, 7, 5, 64)
    assert torch.allclose((out**2).sum(-1), torch.ones(2, 7, 5), atol=1e-5)  # φ(x)·φ(x) = 1 exactly
    lin = make_feature_map([x, x], [0, 1], kind="linear")
    assert lin(torch.randn(2, 4, 3)).shape == (2, 4, 3)
    with pytest.raises(ValueError, match="n_features"):
        make_feature_map([x], [0], n_features=7)


# --- next states through the simulator --------------------------------------------------------


def test_next_states_come_from_restoring_the_recorded_state(demos):
    sim = OneStep(CARTPOLE)
    tr = demos[0]
    nx = sim.step(tr.states[:-1], tr.acts[:, None])
    # stepping the recorded action from each restored state reproduces the recorded next state exactly
    np.testing.assert_array_equal(nx.states[:, 0], tr.states[1:])
    np.testing.assert_array_equal(nx.obs[:, 0], tr.obs[1:])
    # a fresh reset instead of a restore would not
    env = make(CARTPOLE)
    env.reset(seed=12345)
    o, *_ = env.step(int(tr.acts[5]))
    assert not np.allclose(o, tr.obs[6])
    # enumerate: every action, cached for deterministic dynamics
    steps = sim.steps
    allnx = sim.enumerate(tr.states[:-1])
    assert allnx.states.shape == (len(tr), 2, 4) and sim.deterministic
    np.testing.assert_array_equal(allnx.states[np.arange(len(tr)), tr.acts], tr.states[1:])
    assert sim.steps - steps == len(tr)  # the executed actions were cached already: only the others stepped
    again = sim.steps
    sim.enumerate(tr.states[:-1])
    assert sim.steps == again and sim.hits >= 2 * len(tr)


def test_set_state_is_what_the_simulator_calls(demos, monkeypatch):
    import alice_il.algorithms.alice.nextstate as ns

    calls = []
    real = ns.set_state

    def spy(env, state, t=0):
        calls.append(np.array(state))
        real(env, state, t)

    monkeypatch.setattr(ns, "set_state", spy)
    sim = OneStep(CARTPOLE, cache=False)
    s = demos[1].states[:3]
    sim.enumerate(s)
    assert len(calls) >= 6 and any(np.array_equal(c, s[2]) for c in calls)


def test_demos_without_states_are_rejected_with_the_fix(demos, space):
    bare = [Trajectory(obs=tr.obs, acts=tr.acts, labels=tr.labels, rews=tr.rews, terminated=tr.terminated,
                       truncated=tr.truncated) for tr in demos]
    for train, cfg in ((fail, FAILConfig()), (cov_fail, CovFAILConfig())):
        with pytest.raises(DataError, match="re-collect with --record-states"):
            train([bare], CARTPOLE, space, cfg, [0])


# --- the losses -------------------------------------------------------------------------------


def _expert_rows(demos, fmap_seed=0):
    """Learner rows = the expert's own states: the expert policy matches ρ*_{t+1} exactly."""
    sim = OneStep(CARTPOLE)
    tx = flatten(demos)
    nx = sim.enumerate(tx.states)
    z = kernel_next(nx)
    fmap = make_feature_map([tx.next_states.astype(np.float32)], [fmap_seed], n_features=128)
    g = np.minimum(tx.t * 3 // 120, 2)
    rows = Rows(x=pad([tx.obs]), z=pad([z]), n=np.array([len(tx)]), g=pad([g], torch.int64),
                target=pad([z[np.arange(len(z)), tx.labels]]), w=torch.ones(1, len(tx)))
    mu_e, has_e, _ = expert_embeddings(fmap, [tx.next_states.astype(np.float32)], [tx.t], 120, 3)
    return tx, rows, fmap, mu_e, has_e


def _full_diff(e, rows, mu_e):
    """μ_L,b − μ_E,b over all rows (the adversary recomputed on the full data)."""
    onehot = torch.nn.functional.one_hot(rows.g, mu_e.shape[1]).float()
    mu_l = torch.bmm(onehot.transpose(1, 2), e.emb) / onehot.sum(1).clamp_min(1).unsqueeze(-1)
    return mu_l - mu_e


def test_expert_policy_has_zero_loss_and_a_wrong_one_gets_a_gradient(demos, space):
    tx, rows, fmap, mu_e, has_e = _expert_rows(demos)
    pcfg = PolicyConfig().resolved(space)
    valid = torch.ones(1, len(tx))
    # the expert's action distribution (one-hot logits) from the expert's states
    logits = (torch.nn.functional.one_hot(torch.from_numpy(tx.labels), 2).float() * 40 - 20)[None].requires_grad_()
    e = embed(logits, rows, fmap, pcfg, space)
    diff = _full_diff(e, rows, mu_e)
    assert float((diff**2).sum(-1).max()) < 1e-10
    # the mmd2 payoff against the full-data witness, 2<diff, e>: zero. (The unit-ball witness of "mmd"
    # is diff / |diff|, a direction that is arbitrary when |diff| is rounding noise: no value to check.)
    f = torch.nn.functional.one_hot(rows.g, mu_e.shape[1]).float() @ diff[0]
    assert abs(float((_payoff(e, witness(f, "mmd2")) * payoff_scale("mmd2")).sum().detach())) < 1e-5
    pay, value = per_state_payoff(e, fmap(rows.target), "mmd")
    assert float(value.max()) < 1e-3
    # a wrong policy: always push left — positive MMD and a non-zero gradient on the policy
    model = EnsembleMLP([4, 64, 2], 1, seeds=[3])
    with torch.no_grad():
        model.biases[-1][:] = torch.tensor([[[3.0], [-3.0]]]).reshape(model.biases[-1].shape)
    out = model(rows.x)
    e = embed(out, rows, fmap, pcfg, space)
    for objective in ("mmd2", "mmd"):
        model.zero_grad()
        pay, ok, mmd2 = pooled_payoff(e, rows.g, valid, mu_e, has_e, objective)  # LOO witness on the batch
        assert float(mmd2.sum() / ok.sum()) > 1e-3
        ((pay * ok).sum() / ok.sum()).backward(retain_graph=True)
        gnorm = sum(float(p.grad.norm()) for p in model.parameters())
        assert gnorm > 1e-4
    model.zero_grad()
    pay, value = per_state_payoff(e, fmap(rows.target), "mmd")
    assert float(value.mean()) > 1e-2
    pay.mean().backward()
    assert sum(float(p.grad.norm()) for p in model.parameters()) > 1e-4
    # the authors' bug: an adversary that is never recomputed from its zero start gives zero gradient
    model.zero_grad()
    e = embed(model(rows.x), rows, fmap, pcfg, space)
    _payoff(e, torch.zeros_like(e.emb)).sum().backward()
    assert sum(float(p.grad.abs().sum()) for p in model.parameters()) == 0.0


def test_minimising_the_fail_loss_moves_a_wrong_policy_towards_the_expert(demos, space):
    tx, rows, fmap, mu_e, has_e = _expert_rows(demos)
    pcfg = PolicyConfig().resolved(space)
    model = EnsembleMLP([4, 64, 2], 1, seeds=[4])
    xs = (rows.x - rows.x[0].mean(0)) / rows.x[0].std(0)
    rows = rows._replace(x=xs)

    def agree():
        with torch.no_grad():
            return float((model(rows.x)[0].argmax(-1).numpy() == tx.labels).mean())

    before = agree()
    cfg = FAILConfig(lr=3e-3)
    objective = Pooled(fmap, mu_e, has_e, "mmd")
    _, div0 = fit_fail(model, rows, objective, cfg, 1, pcfg, space, [np.random.default_rng(0)])
    _, div = fit_fail(model, rows, objective, cfg, 300, pcfg, space, [np.random.default_rng(0)])
    assert div[0] < 0.5 * div0[0]
    assert agree() > max(before, 0.6) + 0.1


def test_fail_learning_rate_default_depends_on_the_action_space():
    """lr = None: 1e-3 for discrete actions (the calibrated classic-control rows), 1e-4 for
    continuous ones (at 1e-3 the continuous update degrades its BC start on MuJoCo); an explicit
    lr wins, and a non-positive one is refused with its name."""
    discrete, continuous = space_of(make(CARTPOLE)), space_of(make("Pendulum-v1"))
    assert FAILConfig().learning_rate(discrete) == 1e-3 and FAILConfig().learning_rate(continuous) == 1e-4
    assert FAILConfig(lr=3e-3).learning_rate(continuous) == 3e-3
    with pytest.raises(ValueError, match="lr"):
        FAILConfig(lr=0.0).check()


def test_bootstrap_of_the_onpolicy_mmd2_resamples_whole_episodes(demos):
    """One episode: every resample is that episode, so each equals the point estimate; several:
    the resamples spread around it (they differ, and the point estimate lies inside their range)."""
    z = np.concatenate([tr.states[1:] for tr in demos]).astype(np.float32)
    t = np.concatenate([np.arange(len(tr)) for tr in demos])
    fmap = make_feature_map([z], [0], n_features=64)
    horizon = max(len(tr) for tr in demos)
    _, _, joint_e = expert_embeddings(fmap, [z[t < 60]], [t[t < 60]], horizon, 4)
    rng = np.random.default_rng(0)
    point1, one = onpolicy_mmd2_bootstrap(fmap, 0, demos[:1], joint_e[0], horizon, 4, rng, 20)
    assert point1 == onpolicy_mmd2(fmap, 0, demos[:1], joint_e[0], horizon, 4)
    np.testing.assert_allclose(one, point1, rtol=1e-5)
    point, boot = onpolicy_mmd2_bootstrap(fmap, 0, demos, joint_e[0], horizon, 4, rng, 200)
    assert point == onpolicy_mmd2(fmap, 0, demos, joint_e[0], horizon, 4)
    assert boot.shape == (200,) and boot.std() > 0 and boot.min() <= point <= boot.max()


def test_guarded_selection_keeps_the_start_unless_the_evidence_is_clear():
    """mmd takes the lowest MMD²; mmd-guarded only among the start and the iterates that beat the
    start in at least ``level`` of the resamples; continuous actions default to the guarded rule."""
    onp, p_below = [0.5, 0.3, 0.4, float("nan")], [0.0, 0.6, 0.95, 1.0]
    assert choose_iterate(onp, p_below, "mmd", 0.9) == 1
    assert choose_iterate(onp, p_below, "mmd-guarded", 0.95) == 2
    assert choose_iterate(onp, p_below, "mmd-guarded", 0.99) == 0
    assert choose_iterate(onp, p_below, "last", 0.9) == 3
    discrete, continuous = space_of(make(CARTPOLE)), space_of(make("Pendulum-v1"))
    assert FAILConfig().selection_rule(discrete) == "mmd" and FAILConfig().selection_rule(continuous) == "mmd-guarded"
    assert FAILConfig(selection="last").selection_rule(continuous) == "last"


def test_continuous_score_function_gradient_is_finite_and_nonzero():
    env_id = "Pendulum-v1"
    sp = space_of(make(env_id))
    trajs = rollout(env_id, RandomPolicy(sp, seed=0), 2, seed=3, record_states=True, max_steps=40)
    tx = flatten(trajs)
    sim = OneStep(env_id, cache=False)
    pcfg = PolicyConfig(head="gaussian").resolved(sp)
    model = EnsembleMLP([3, 16, 2], 1, seeds=[0])
    K = 6
    rng = np.random.default_rng(0)
    acts = rng.uniform(-2, 2, (len(tx), K, 1)).astype(np.float32)
    nx = sim.step(tx.states, acts)
    target = sim.step(tx.states, tx.labels[:, None])
    z, zt = kernel_next(nx), kernel_next(target)[:, 0]
    fmap = make_feature_map([zt], [0], n_features=64)
    x = torch.from_numpy(tx.obs)[None]
    with torch.no_grad():
        from alice_il.policies.heads import log_prob

        lp_old = log_prob(model(x), torch.from_numpy(acts)[None], pcfg, sp)
    rows = Rows(x=x, z=torch.from_numpy(z)[None], n=np.array([len(tx)]), acts=torch.from_numpy(acts)[None], logp_old=lp_old)
    e = embed(model(x), rows, fmap, pcfg, sp)
    assert torch.allclose(e.ratio, torch.ones_like(e.ratio), atol=1e-5)  # θ = θ_old
    pay, value = per_state_payoff(e, fmap(torch.from_numpy(zt)[None]), "mmd")
    pay.mean().backward()
    grads = [p.grad for p in model.parameters()]
    assert all(torch.isfinite(g).all() for g in grads) and sum(float(g.norm()) for g in grads) > 0
    assert float(value.mean()) > 0


def test_configs_are_strict():
    with pytest.raises(ConfigError, match="bandwidth"):
        from_dict(FAILConfig, {"bandwidht": 2}, where="params")
    # the chosen design: the paper's IPM, RFF features of next simulator states, the BC start, the
    # exact adversary on every minibatch, no trust-region redraws, the fixed clip, K and guard level
    for removed in ("objective", "features", "time_buckets", "start", "bc_weight", "resample_every", "standardize",
                    "adversary_every", "kernel_input", "target_kl", "action_samples", "ratio_clip", "guard_level"):
        with pytest.raises(ConfigError, match=removed):
            from_dict(FAILConfig, {removed: 1}, where="params")
    for removed in ("adversary", "min_learner", "ratio_on", "self_normalize"):  # Loss 3: state adversary, state ratio
        with pytest.raises(ConfigError, match=removed):
            from_dict(CovFAILConfig, {removed: 1}, where="params")
    CovFAILConfig(variant="forward").check()
    cfg = from_dict(CovFAILConfig, {"alpha": 0.5, "window": 3}, where="params")
    cfg.check()
    with pytest.raises(ValueError, match="adversary"):
        FAILConfig(adversary="action").check()
    with pytest.raises(ValueError, match="stationary"):
        FAILConfig(adversary="state-action", variant="forward").check()
    with pytest.raises(ValueError, match="window"):
        CovFAILConfig(window=-1).check()


# --- the state–action adversary ----------------------------------------------------------------


def _brute_pair_embedding(states, prev, probs_of, fmap, n_actions):
    """Σ_a π(a|s) Σ_a' π(a'|s'_a) φ(s'_a, a') state by state, through a fresh env restored to each s,
    with φ(s', a') = e_{a'} ⊗ φ(s') (a terminated s'_a has no next action)."""
    env = make(CARTPOLE)
    env.reset(seed=0)
    out = []
    for s, pv in zip(states, prev):
        p = probs_of(env_obs(env, s)[None], pv[None])[0]
        e = torch.zeros(n_actions * fmap.dim, dtype=torch.float64)
        for a in range(n_actions):
            set_state(env, s, 0)
            o, _, term, _, _ = env.step(a)
            from alice_il.envs import get_state

            phi = fmap(torch.from_numpy(get_state(env).astype(np.float32))[None, None])[0, 0].double()
            if term:
                continue
            q = probs_of(np.asarray(o, dtype=np.float32)[None], np.concatenate([[a], pv[:-1]])[None])[0]
            for a2 in range(n_actions):
                e[a2 * fmap.dim:(a2 + 1) * fmap.dim] += p[a] * q[a2] * phi
        out.append(e)
    return torch.stack(out)


def env_obs(env, s):
    """The observation of simulator state s (CartPole: the state itself)."""
    set_state(env, s, 0)
    return np.asarray(env.unwrapped.state, dtype=np.float32)


def _pair_rows(demos, space, history=2):
    """Rows of a few expert states (one of them about to fall: both next states terminate) with the
    state–action inputs built by the production code, a policy reading two previous actions, its model."""
    from types import SimpleNamespace

    from alice_il.algorithms.alice.fail_fit import member_features, next_features

    tx = flatten(demos, history=history)
    states = np.concatenate([tx.states[[0, 7, 30, 55]], [[0.1, 0.3, 0.209, 0.6]]])
    prev = np.concatenate([tx.prev_acts[[0, 7, 30, 55]], [[1, 0]]])
    obs = states.astype(np.float32)
    pcfg = PolicyConfig(history=history).resolved(space)
    norm = SimpleNamespace(mean=np.array([0.0, 0.1, 0.0, -0.1, 0.5, 0.5, 0.4, 0.6], np.float32),
                           std=np.array([1.0, 2.0, 0.3, 1.5, 0.5, 0.5, 0.6, 0.4], np.float32))
    nx = OneStep(CARTPOLE).enumerate(states)
    xn, live = next_features(nx, prev, pcfg, space, norm)
    x = member_features(obs, prev, pcfg, space, norm)
    fmap = make_feature_map([tx.next_states.astype(np.float32)], [0], n_features=16)
    rows = Rows(x=torch.from_numpy(x)[None], z=torch.from_numpy(kernel_next(nx))[None], n=np.array([len(x)]),
                g=torch.zeros(1, len(x), dtype=torch.int64), xn=torch.from_numpy(xn)[None], live=torch.from_numpy(live)[None])
    model = EnsembleMLP([x.shape[1], 8, 2], 1, seeds=[5])

    def probs_of(o, pv):
        f = torch.from_numpy(member_features(o, pv, pcfg, space, norm))[None]
        with torch.no_grad():
            return torch.softmax(model(f)[0], -1).double()

    return states, prev, rows, model, fmap, pcfg, probs_of, nx


def test_state_action_embedding_equals_brute_force(demos, space):
    from alice_il.algorithms.alice.fail_fit import model_embed

    states, prev, rows, model, fmap, pcfg, probs_of, nx = _pair_rows(demos, space)
    assert nx.terminated[-1].all() and not nx.terminated[:-1].any()
    e = model_embed(model, rows, fmap, pcfg, space)
    brute = _brute_pair_embedding(states, prev, probs_of, fmap, 2)
    assert e.emb.shape == (1, len(states), 2 * fmap.dim)
    torch.testing.assert_close(e.emb[0].double(), brute, atol=1e-5, rtol=1e-5)
    assert float(e.emb[0, -1].abs().max()) == 0.0  # both actions end the episode: no next action, no mass
    # the payoff is ⟨f, e(s)⟩ for a fixed witness f, with a gradient through π(a|s) *and* π(a'|s'_a)
    out = model(rows.x).detach().requires_grad_()
    out_next = model(rows.xn.reshape(1, -1, rows.xn.shape[-1])).reshape(1, len(states), 2, 2).detach().requires_grad_()
    e = embed(out, rows, fmap, pcfg, space, out_next)
    f = torch.randn(1, len(states), 2 * fmap.dim)
    pay = _payoff(e, f)
    torch.testing.assert_close(pay, (f * e.emb).sum(-1), atol=1e-5, rtol=1e-5)
    pay.sum().backward()
    assert float(out.grad[0, :-1].abs().sum()) > 1e-4 and float(out_next.grad[0, :-1].abs().sum()) > 1e-4
    assert float(out_next.grad[0, -1].abs().sum()) == 0.0  # terminated next states: nothing to move


def test_expert_state_action_embedding_is_the_mean_over_consecutive_pairs(demos):

    z, a, t = next_pairs(demos)
    assert len(z) == sum(len(tr) - 1 for tr in demos)
    fmap = make_feature_map([z], [0], n_features=16)
    mu, has, _ = expert_embeddings(fmap, [z], [t], 120, 3, [a], 2)
    sums, cnt = torch.zeros(3, 32, dtype=torch.float64), torch.zeros(3)
    for tr in demos:
        for k in range(len(tr) - 1):  # the pair (s*_{k+1}, a*_{k+1}) of transition k
            phi = fmap(torch.from_numpy(tr.states[k + 1].astype(np.float32))[None, None])[0, 0].double()
            b = min(k * 3 // 120, 2)
            sums[b, int(tr.labels[k + 1]) * 16:(int(tr.labels[k + 1]) + 1) * 16] += phi
            cnt[b] += 1
    torch.testing.assert_close(mu[0].double(), sums / cnt[:, None].double(), atol=1e-5, rtol=1e-5)
    assert has[0].all()


def test_state_action_adversary_gradient_is_nonzero_and_reaches_the_next_action(demos, space):
    _, _, rows, model, fmap, pcfg, _, _ = _pair_rows(demos, space)
    from alice_il.algorithms.alice.fail_fit import model_embed

    tx = flatten(demos)
    pz, pa, pt = next_pairs(demos)
    mu_e, has_e, _ = expert_embeddings(fmap, [pz], [pt * 0], 120, 1, [pa], 2)
    assert len(tx)
    for objective in ("mmd", "mmd2"):
        model.zero_grad()
        e = model_embed(model, rows, fmap, pcfg, space)
        pay, ok, mmd2 = pooled_payoff(e, rows.g, torch.ones(1, rows.x.shape[1]), mu_e, has_e, objective)
        assert float(mmd2.sum() / ok.sum()) > 1e-3
        ((pay * ok).sum() / ok.sum()).backward()
        assert sum(float(p.grad.norm()) for p in model.parameters()) > 1e-4
    # with π(a|s) held fixed, the next action alone still carries a gradient
    model.zero_grad()
    out_next = model(rows.xn.reshape(1, -1, rows.xn.shape[-1])).reshape(1, rows.x.shape[1], 2, 2)
    e = embed(model(rows.x).detach(), rows, fmap, pcfg, space, out_next)
    pay, ok, _ = pooled_payoff(e, rows.g, torch.ones(1, rows.x.shape[1]), mu_e, has_e, "mmd")
    ((pay * ok).sum() / ok.sum()).backward()
    assert sum(float(p.grad.norm()) for p in model.parameters()) > 1e-4


def test_state_action_adversary_refuses_continuous_actions():
    sp = space_of(make("Pendulum-v1"))
    trajs = rollout("Pendulum-v1", RandomPolicy(sp, seed=0), 1, seed=3, record_states=True, max_steps=10)
    with pytest.raises(ValueError, match="discrete actions"):
        fail([trajs], "Pendulum-v1", sp, FAILConfig(adversary="state-action"), [0], progress=False)


# --- ALICE-Cov-FAIL forward -------------------------------------------------------------------------


def test_cov_fail_forward_trains_a_time_indexed_policy(demos, space):
    from alice_il.policies.nonstationary import TimeIndexedPolicy

    cfg = CovFAILConfig(variant="forward", episodes=3, steps_per_t=5, window=2,
                        bc=BCConfig(fit=FitConfig(steps=50)))
    res = cov_fail([demos], CARTPOLE, space, cfg, [0], progress=False)
    pol, info = res.policies[0], res.members[0].info
    T = max(len(tr) for tr in demos)
    assert isinstance(pol, TimeIndexedPolicy) and pol.horizon == T == info["horizon_trained"]
    assert info["variant"] == "forward" and info["expert_queries"] == 0 and np.isfinite(info["loss"])
    assert 0 < info["ess_fraction"] <= 1 and info["kept_steps"] == 0
    assert info["uniform_steps"] < T  # the ratio reweighed most steps
    assert len(res.history) == T and all(np.isfinite(h["losses/cov_fail_ipm"]) for h in res.history)
    w0 = res.members[0].also_evaluate["init"].model.weights[0][0]
    ws = [pol.model.weights[0][t] for t in (0, T // 2, T - 1)]
    assert all(not torch.equal(w, w0) for w in ws) and not torch.equal(ws[0], ws[-1])  # warm-started, then moved on
    # the policy acts per step
    tx = flatten(demos)
    a = pol.act(tx.obs[:5], tx.prev_acts[:5], tx.t[:5])
    assert a.shape == (5,) and set(a.tolist()) <= {0, 1}


# --- end to end through the runner (tiny budgets) ----------------------------------------------


@pytest.mark.parametrize("algo,params", [
    ("alice-fail", {"iterations": 1, "steps": 30, "episodes": 2}),
    ("alice-fail", {"variant": "forward", "steps_per_t": 2, "episodes": 3}),
    ("alice-cov-fail", {"iterations": 1, "steps": 30, "episodes": 2}),
    ("alice-fail", {"iterations": 1, "steps": 30, "episodes": 2, "adversary": "state-action"}),
    ("alice-cov-fail", {"variant": "forward", "steps_per_t": 2, "episodes": 2, "window": 2}),
])
def test_runner_rows_have_zero_expert_queries_and_log_the_loss(algo, params):
    from alice_il.experiments.runner import run_cell

    cfg = RunConfig(env=CARTPOLE, algo=algo, expert="alice_il.experts.scripted:cartpole", demos=3, steps=200,
                    eval_episodes=2, heldout=0, max_steps=60, params=params)
    rows = run_cell(cfg, [0, 1], store=None, progress=False)
    for r in rows:
        assert r["expert_queries"] == 0
        assert r["loss"] is not None and np.isfinite(r["loss"])
        assert np.isfinite(r["init_return"]) and r["return_mean"] > 0
        if params.get("variant") != "forward":
            assert np.isfinite(r["mmd2"]) and r["selected_iterate"] in (0, 1)


def test_continuous_actions_through_the_runner():
    from alice_il.experiments.runner import run_cell

    cfg = RunConfig(env="Pendulum-v1", algo="alice-fail", demos=2, steps=100, eval_episodes=2, heldout=0, max_steps=30,
                    params={"iterations": 1, "steps": 10, "episodes": 2})
    for r in run_cell(cfg, [0], store=None, progress=False):
        assert r["expert_queries"] == 0 and np.isfinite(r["loss"]) and np.isfinite(r["init_return"])


def test_continuous_fail_starts_from_the_library_bc_acting_bit_for_bit():
    """Continuous actions: FAIL's start is the library's BC row's policy given a Gaussian head; where
    the selection keeps the start (here: no refits) the row returns and evaluates the BC policy
    itself, so it is BC's row bit for bit."""
    from dataclasses import replace

    from alice_il.experiments.runner import run_cell

    base = RunConfig(env="Pendulum-v1", algo="bc", demos=3, steps=150, eval_episodes=3, heldout=0, max_steps=40)
    fail = replace(base, algo="alice-fail", params={"iterations": 0, "episodes": 2})
    bc, = run_cell(base, [3], store=None, progress=False)
    start, = run_cell(fail, [3], store=None, progress=False)
    assert start["init_return"] == start["return_mean"] == bc["return_mean"]
    assert start["init_mismatch"] == start["mismatch"] == bc["mismatch"] and start["selected_iterate"] == 0
    refit, = run_cell(replace(fail, params={**fail.params, "iterations": 1, "steps": 20, "selection": "last"}), [3],
                      store=None, progress=False)
    assert refit["selected_iterate"] == 1 and refit["init_return"] == bc["return_mean"]
    assert refit["return_mean"] != bc["return_mean"]  # a refitted iterate is returned as itself


def test_gaussian_head_keeps_the_mean_and_sets_the_residual_std():
    from dataclasses import replace

    from alice_il.algorithms.bc import train_bc
    from alice_il.policies.heads import decode

    sp = space_of(make("Pendulum-v1"))
    trajs = rollout("Pendulum-v1", RandomPolicy(sp, seed=0), 2, seed=5, max_steps=25)
    det = BCConfig(policy=PolicyConfig(head="deterministic", hidden=(16,)))
    p, = train_bc([trajs], sp, replace(det, fit=replace(det.fit, steps=50)), [0], progress=False).policies
    g = gaussian_head(p, trajs, PolicyConfig(head="gaussian", hidden=(16,)).resolved(sp))
    tx = flatten(trajs)
    assert np.allclose(g.act(tx.obs, tx.prev_acts), p.act(tx.obs, tx.prev_acts), rtol=0, atol=1e-6)
    x = torch.from_numpy(((tx.obs - p.mean) / p.std).astype(np.float32))
    with torch.no_grad():
        _, log_std = decode(g.model.member_forward(0, x), g.cfg, sp)
    rms = np.sqrt(np.mean((p.act(tx.obs, tx.prev_acts) - tx.labels) ** 2, axis=0)) / ((sp.high - sp.low) / 2)
    assert log_std is not None and np.allclose(log_std.numpy(), np.log(rms), atol=1e-5)


def test_runner_rejects_unknown_params():
    from alice_il.experiments.runner import run_cell

    cfg = RunConfig(env=CARTPOLE, algo="alice-fail", expert="alice_il.experts.scripted:cartpole", demos=2, steps=10,
                    eval_episodes=1, heldout=0, max_steps=20, params={"alpha": 0.5})
    with pytest.raises(ConfigError, match="alpha"):
        run_cell(cfg, [0], store=None, progress=False)


# --- learning tests ------------------------------------------------------------------------------


def _learning_run(train, cfg_cls, **params):
    from alice_il.data import collect_demos
    from alice_il.experts import load_expert
    from alice_il.metrics import evaluate

    expert = load_expert(None, CARTPOLE)
    sp = space_of(make(CARTPOLE))
    seeds = [0, 1]
    demo_sets = [collect_demos(CARTPOLE, expert, 25, seed=1_000_000 * (s + 1)) for s in seeds]
    cfg = cfg_cls(bc=BCConfig(fit=FitConfig(steps=20_000)), **params)
    res = train(demo_sets, CARTPOLE, sp, cfg, seeds, progress=False)
    out = []
    for p, info in ((m.policy, m.info) for m in res.members):
        ev = evaluate(p, CARTPOLE, n_episodes=20, seed=2_000_000_000, space=sp, expert=expert)
        out.append((ev.return_mean, ev.mismatch, info))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["alice-fail", "alice-cov-fail"])
def test_fail_variants_learn_cartpole_from_25_demos(name):
    train, cfg_cls = {"alice-fail": (fail, FAILConfig), "alice-cov-fail": (cov_fail, CovFAILConfig)}[name]
    for ret, mm, info in _learning_run(train, cfg_cls, iterations=2, steps=1000):
        print(name, ret, mm, info["selected_iterate"], info["iterate_returns"], info["iterate_mmd2"])
        assert info["expert_queries"] == 0
        assert ret >= 450
        assert min(info["iterate_returns"][1:]) >= 450  # every refit, not only a selected BC start


def test_set_state_roundtrip_used_by_forward_rollins(space):
    # forward roll-ins advance through cached next states; those must equal real env steps
    sim = OneStep(CARTPOLE)
    env = make(CARTPOLE)
    env.reset(seed=5)
    from alice_il.envs import get_state

    s0 = get_state(env)
    nx = sim.enumerate(s0[None])
    set_state(env, s0, 0)
    o, *_ = env.step(1)
    np.testing.assert_array_equal(nx.obs[0, 1], o)
