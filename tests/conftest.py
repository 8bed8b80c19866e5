import os

import alice_il  # noqa: F401  (before NumPy: it pins NumPy's BLAS kernel; alice_il/blas.py)

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np
import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _data_dir(tmp_path_factory, monkeypatch):
    # every test session writes generated data into one temporary data folder
    d = tmp_path_factory.getbasetemp() / "alice-il-data"
    monkeypatch.setenv("ALICE_IL_DATA", str(d))
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)  # a user's Minari folder is never read or written
    monkeypatch.delenv("ALICE_IL_RESULTS", raising=False)  # the checkout's shipped rows unless a test names others
    # no cache of fits: a test that compares two trainings (batch independence, a patched learner) must train both;
    # tests/test_fit_cache.py turns it on
    monkeypatch.setenv("ALICE_IL_FIT_CACHE", "0")
    yield


class PDCartPole:
    """A scripted CartPole controller used as a cheap stand-in expert in unit tests."""

    history = 0
    id = "pd-cartpole"

    def label(self, obs):
        obs = np.asarray(obs)
        return (obs[:, 2] * 10 + obs[:, 3] * 2 + obs[:, 0] * 0.5 + obs[:, 1] * 1.0 > 0).astype(np.int64)

    def act(self, obs, prev, t):
        return self.label(obs)


@pytest.fixture
def pd_expert():
    from alice_il.envs import make, space_of

    expert = PDCartPole()
    expert.space = space_of(make("CartPole-v1"))
    return expert


@pytest.fixture
def reacher_cell():
    """`easy-mujoco`'s Reacher-v5 cell (its BC cell: 25 demonstrations, MLP (512, 512)), for the
    zero-query algorithms' MuJoCo "reaches the expert" tests (studies/zq-reacher)."""
    from alice_il.experiments.suites import load_suite

    return next(c for c in load_suite("easy-mujoco").cells if c.algo == "bc" and c.env == "Reacher-v5")


os.environ.setdefault("MPLBACKEND", "Agg")


def _assert_restore_replays(env, *, seed, warm, actions, disturb_seed, disturb=(), to_env=lambda a: a, min_len=1):
    """Warm the env up from ``reset(seed)`` with ``warm`` actions, save its simulator state, then replay
    ``actions`` from that state twice, the second time after disturbing the env (another reset and the
    ``disturb`` actions): observations, rewards and done flags must match bit for bit, over more than
    ``min_len`` steps. Returns the state."""
    from alice_il.envs import get_state, observe, set_state

    env.reset(seed=seed)
    for a in warm:
        env.step(to_env(a))
    state, t = get_state(env), len(warm)

    def replay():
        set_state(env, state, t)
        out = [(observe(env).copy(), 0.0, False, False)]
        for a in actions:
            o, r, term, trunc, _ = env.step(to_env(a))
            out.append((np.array(o, copy=True), r, term, trunc))
            if term or trunc:
                break
        return out

    first = replay()
    env.reset(seed=disturb_seed)
    for a in disturb:
        env.step(to_env(a))
    second = replay()
    assert len(first) == len(second) > min_len
    for (o1, r1, te1, tr1), (o2, r2, te2, tr2) in zip(first, second):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and te1 == te2 and tr1 == tr2
    return state


@pytest.fixture
def assert_restore_replays():
    """``get_state`` / ``set_state`` round trip: see ``_assert_restore_replays``."""
    return _assert_restore_replays


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Say how many shipped reference rows the installed code would not reproduce (not a failure:
    `make release-check` is the gate before a release)."""
    try:
        from alice_il.experiments import shipped

        rows = shipped.entries()
        old = shipped.stale(rows)
    except Exception as e:  # the summary never fails a run
        terminalreporter.write_line(f"shipped rows: not checked ({type(e).__name__}: {e})")
        return
    if rows:
        terminalreporter.write_line(f"shipped rows: {len(old)} of {len(rows)} stale for this code"
                                    + (" (make release-check lists them)" if old else ""))
