import numpy as np
import pytest

from alice_il.data import Noise, collect_demos, load_demos, rollout, save_demos, summarize
from alice_il.types import DataError


def test_rollout_is_independent_of_parallelism(pd_expert):
    a = rollout("CartPole-v1", pd_expert, 5, seed=10, n_envs=1, noise=Noise(eps=0.2), max_steps=60)
    b = rollout("CartPole-v1", pd_expert, 5, seed=10, n_envs=4, noise=Noise(eps=0.2), max_steps=60)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.acts, y.acts)


def test_noisy_demonstrator_keeps_expert_labels(pd_expert):
    trajs = rollout("CartPole-v1", pd_expert, 4, seed=0, noise=Noise(eps=0.3), record_states=True)
    for tr in trajs:
        np.testing.assert_array_equal(tr.labels, pd_expert.label(tr.obs[:-1]))
        assert tr.states is not None and tr.states.shape == (len(tr) + 1, 4)
        np.testing.assert_allclose(tr.states[:, :], tr.obs, rtol=1e-6, atol=1e-6)
    flips = np.mean(np.concatenate([tr.acts != tr.labels for tr in trajs]))
    assert 0.08 < flips < 0.22  # ε = 0.3 random actions: half of them coincide with the label


def test_demos_round_trip(tmp_path, pd_expert):
    trajs = rollout("CartPole-v1", pd_expert, 3, seed=0, record_states=True, max_steps=40)
    p = save_demos(tmp_path / "d.npz", trajs, {"env_id": "CartPole-v1"})
    back, meta = load_demos(p)
    assert meta["format"] == "alice-il-demos" and meta["version"] == 1 and meta["n"] == 3
    for x, y in zip(trajs, back):
        for k in ("obs", "acts", "labels", "rews", "states"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))
        assert (x.terminated, x.truncated) == (y.terminated, y.truncated)
    assert "trajectories 3" in summarize(back, meta)
    assert not list(tmp_path.glob("*.tmp"))


def test_demos_info_prints_labels_from(tmp_path, pd_expert, capsys):
    from alice_il import cli

    trajs = rollout("CartPole-v1", pd_expert, 2, seed=0, max_steps=20)
    plain = save_demos(tmp_path / "plain.npz", trajs, {"env_id": "CartPole-v1"})
    imported = save_demos(tmp_path / "imported.npz", trajs, {"env_id": "CartPole-v1", "labels_from": "actions"})
    assert cli.main(["demos", "info", str(imported)]) == 0
    assert "labels from actions" in capsys.readouterr().out
    assert cli.main(["demos", "info", str(plain)]) == 0
    assert "labels from" not in capsys.readouterr().out


def test_corrupt_demo_file_gives_clear_error(tmp_path):
    p = tmp_path / "bad.npz"
    p.write_bytes(b"not a zip at all")
    with pytest.raises(DataError, match="not a valid alice-il-demos file.*re-collect"):
        load_demos(p)
    with pytest.raises(DataError, match="no demonstration file"):
        load_demos(tmp_path / "missing.npz")


def _cut_acts(arrays):
    arrays["acts"] = arrays["acts"][:-3]


def _nan_obs(arrays):
    arrays["obs"][5, 2] = np.nan


@pytest.mark.parametrize(("edit", "message"), [(_cut_acts, "lengths disagree"), (_nan_obs, "NaN")])
def test_damaged_demo_arrays_are_rejected(tmp_path, pd_expert, edit, message):
    trajs = rollout("CartPole-v1", pd_expert, 2, seed=0, max_steps=20)
    p = save_demos(tmp_path / "d.npz", trajs)
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(DataError, match=message):
        load_demos(tmp_path / "bad.npz")


def test_collect_demos_is_cached_and_bit_identical(pd_expert):
    a = collect_demos("CartPole-v1", pd_expert, 3, seed=5, noise=Noise(eps=0.1))
    b = collect_demos("CartPole-v1", pd_expert, 3, seed=5, noise=Noise(eps=0.1))
    c = collect_demos("CartPole-v1", pd_expert, 3, seed=5, noise=Noise(eps=0.1), cache=False)
    for x, y, z in zip(a, b, c):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.obs, z.obs)


def test_collect_demos_cache_hits(pd_expert, monkeypatch):
    """The second identical request is served from the cached file, not rolled out again."""
    import alice_il.data.demos as demos

    a = collect_demos("CartPole-v1", pd_expert, 2, seed=17, noise=Noise(eps=0.1))

    def no_rollout(*args, **kwargs):
        raise AssertionError("the demonstrations cache missed")

    monkeypatch.setattr(demos, "rollout", no_rollout)
    b = collect_demos("CartPole-v1", pd_expert, 2, seed=17, noise=Noise(eps=0.1))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.states, y.states)


def test_collect_demos_records_states_when_the_env_has_them(pd_expert):
    assert collect_demos("CartPole-v1", pd_expert, 1, seed=3)[0].states is not None
    assert collect_demos("CartPole-v1", pd_expert, 1, seed=3, record_states=False)[0].states is None
