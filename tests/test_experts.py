"""Experts: shipped experts, exported format vs SB3, .zip / scripted / unknown specs, cache."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

from alice_il.envs import make
from alice_il.experts import (
    RECIPES,
    Expert,
    ExpertError,
    evaluate,
    load_expert,
    shipped_experts,
    train_expert,
)
from alice_il.types import Policy

BENCHMARK = ["Acrobot-v1", "CartPole-v1", "MountainCar-v0", "Pendulum-v1"]


def random_obs(env_id: str, n: int = 256, seed: int = 0) -> np.ndarray:
    """Start states plus Gaussian noise: covers the region an expert acts in, and beyond."""
    env = make(env_id)
    starts = np.stack([env.reset(seed=seed + i)[0] for i in range(n)])
    rng = np.random.default_rng(seed)
    return (starts + rng.normal(size=starts.shape) * (starts.std(axis=0) + 0.5)).astype(np.float32)


# --- shipped experts ------------------------------------------------------------------------


def test_benchmark_experts_are_shipped() -> None:
    assert set(BENCHMARK) <= set(shipped_experts())


def test_a_namespaced_shipped_expert_is_listed_by_its_full_id(tmp_path, monkeypatch) -> None:
    import alice_il.experts.load as load

    for env_id in ("CartPole-v1", "alice_il/AntNoContact-v5"):
        (tmp_path / env_id).mkdir(parents=True)
        (tmp_path / env_id / "card.json").write_text("{}")
    monkeypatch.setattr(load, "ZOO", tmp_path)
    assert load.shipped_experts() == ["CartPole-v1", "alice_il/AntNoContact-v5"]


def test_shipped_experts_load_without_sb3() -> None:
    code = (
        "import sys, numpy as np\n"
        "from alice_il.experts import load_expert, shipped_experts\n"
        "for env_id in shipped_experts():\n"
        "    e = load_expert(None, env_id)\n"
        "    e.label(np.zeros((3, *e.space.obs_shape), np.float32))\n"
        "print(sorted(m for m in sys.modules if m.startswith(('stable_baselines3', 'sbx', 'jax'))))\n"
        "print(sorted(m for m in sys.modules if m.startswith('alice_il.experts.training.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    # neither SB3 nor the trainer is imported, nor the recipe tables (alice_il.experts.RECIPES, imported when named)
    assert out.stdout.strip().splitlines()[-2:] == ["[]", "[]"]


@pytest.mark.parametrize("env_id", BENCHMARK)
def test_shipped_expert_reaches_its_card_return(env_id: str) -> None:
    expert = load_expert("zoo", env_id)
    card = expert.card
    assert card["sb3_agreement"].get("action_match", 1.0) == 1.0
    assert card["sb3_agreement"].get("max_abs_diff", 0.0) < 1e-4
    returns, _ = evaluate(expert, 5, seed=card["eval"]["seed"])
    assert returns.mean() >= card["return_mean"] - 2 * card["return_std"] - 1e-6


def test_cartpole_shipped_expert_is_expert_level() -> None:
    returns, _ = evaluate(load_expert(None, "CartPole-v1"), 5)
    assert returns.mean() >= 475


def test_expert_is_a_policy_and_labels_batches() -> None:
    expert = load_expert(None, "Pendulum-v1")
    assert isinstance(expert, Policy) and expert.history == 0
    obs = random_obs("Pendulum-v1", 16)
    acts = expert.label(obs)
    assert acts.shape == (16, 1) and acts.dtype == np.float32
    assert np.all(acts >= -2.0) and np.all(acts <= 2.0)
    np.testing.assert_array_equal(expert.act(obs, np.zeros((16, 0, 1)), np.zeros(16, np.int64)), acts)
    np.testing.assert_array_equal(expert.label(obs), acts)  # deterministic
    discrete = load_expert(None, "CartPole-v1").label(random_obs("CartPole-v1", 8))
    assert discrete.shape == (8,) and discrete.dtype == np.int64


def test_label_rejects_unbatched_observation() -> None:
    with pytest.raises(ExpertError, match=r"obs\[None\]"):
        load_expert(None, "CartPole-v1").label(np.zeros(4))


def test_shipped_expert_for_another_env_is_rejected(tmp_path) -> None:
    from alice_il.experts.load import ZOO

    with pytest.raises(ExpertError, match="trained for CartPole-v1, not Acrobot-v1"):
        load_expert(str(ZOO / "CartPole-v1"), "Acrobot-v1")


def test_corrupt_weights_are_detected(tmp_path) -> None:
    from alice_il.experts.load import ZOO

    shutil.copytree(ZOO / "CartPole-v1", tmp_path / "e")
    w = tmp_path / "e" / "weights.safetensors"
    w.write_bytes(w.read_bytes()[:-8] + b"\0" * 8)
    with pytest.raises(ExpertError, match="sha256"):
        load_expert(str(tmp_path / "e"), "CartPole-v1")


def test_missing_shipped_expert_names_shipped_and_fix() -> None:
    with pytest.raises(ExpertError) as e:
        load_expert(None, "MountainCarContinuous-v0")
    assert "CartPole-v1" in str(e.value) and "alice-il expert train MountainCarContinuous-v0" in str(e.value)


# --- exported forward pass == SB3 predict ---------------------------------------------------


def _fresh(algo: str, env_id: str, normalize: bool = False):
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

    venv: VecEnv = DummyVecEnv([lambda: make(env_id)])
    if normalize:  # give the statistics non-trivial values
        venv = VecNormalize(venv)
        venv.reset()
        for _ in range(50):
            venv.step(np.array([venv.action_space.sample()]))
    kwargs = {"buffer_size": 1000} if algo in ("DQN", "SAC", "TD3") else {}
    return getattr(sb3, algo)("MlpPolicy", venv, seed=0, device="cpu", **kwargs)


@pytest.mark.parametrize(
    ("algo", "env_id", "normalize"),
    [
        ("PPO", "CartPole-v1", False),
        ("PPO", "Acrobot-v1", True),
        ("PPO", "Pendulum-v1", True),
        ("A2C", "CartPole-v1", False),
        ("DQN", "MountainCar-v0", False),
        ("SAC", "Pendulum-v1", False),
        ("TD3", "Pendulum-v1", True),
    ],
)
def test_exported_forward_matches_sb3_predict(tmp_path, algo: str, env_id: str, normalize: bool) -> None:
    from alice_il.experts.training.train import export_model

    model = _fresh(algo, env_id, normalize)
    card = export_model(model, tmp_path, env_id=env_id, eval_episodes=1)
    expert = load_expert(str(tmp_path), env_id)
    assert (card["obs_norm"] is not None) == normalize
    obs = random_obs(env_id)
    vecnorm = model.get_vec_normalize_env()
    theirs = model.predict(vecnorm.normalize_obs(obs) if vecnorm else obs, deterministic=True)[0]
    if expert.space.discrete:
        np.testing.assert_array_equal(expert.label(obs), theirs)
        assert card["sb3_agreement"]["action_match"] == 1.0
    else:
        np.testing.assert_allclose(expert.label(obs), theirs, atol=1e-5)
        assert card["sb3_agreement"]["max_abs_diff"] < 1e-5


# --- SB3 .zip specs -------------------------------------------------------------------------


def test_zip_expert_matches_predict_with_the_named_vecnormalize(tmp_path) -> None:
    model = _fresh("PPO", "Acrobot-v1", normalize=True)
    model.save(tmp_path / "model.zip")
    model.get_vec_normalize_env().save(str(tmp_path / "vecnormalize.pkl"))
    with pytest.raises(ExpertError, match="trust-pickle"):
        load_expert(str(tmp_path / "model.zip"), "Acrobot-v1")
    plain = load_expert(str(tmp_path / "model.zip"), "Acrobot-v1", trust_pickle=True)
    assert plain.card["vecnormalize"] is None  # the pkl beside the zip is not picked up on its own
    expert = load_expert(str(tmp_path / "model.zip"), "Acrobot-v1", trust_pickle=True,
                         vecnormalize=tmp_path / "vecnormalize.pkl")
    assert expert.card["kind"] == "sb3-zip" and expert.card["forward"] == "exported"
    assert expert.card["vecnormalize"] is not None
    obs = random_obs("Acrobot-v1")
    theirs = model.predict(model.get_vec_normalize_env().normalize_obs(obs), deterministic=True)[0]
    np.testing.assert_array_equal(expert.label(obs), theirs)


def test_zip_for_another_env_names_both_spaces(tmp_path) -> None:
    model = _fresh("PPO", "Acrobot-v1")
    model.save(tmp_path / "acrobot.zip")
    with pytest.raises(ExpertError) as e:
        load_expert(str(tmp_path / "acrobot.zip"), "CartPole-v1", trust_pickle=True)
    msg = str(e.value)
    assert str(model.observation_space) in msg and str(make("CartPole-v1").observation_space) in msg


def test_missing_zip_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(ExpertError, match="does not exist"):
        load_expert(str(tmp_path / "nope.zip"), "CartPole-v1")


# --- scripted and unknown specs -------------------------------------------------------------


def test_scripted_cartpole_expert_scores_500() -> None:
    expert = load_expert("alice_il.experts.scripted:cartpole", "CartPole-v1")
    assert expert.card["kind"] == "scripted"
    returns, _ = evaluate(expert, 3)
    assert returns.min() == 500


@pytest.fixture
def fake_module(monkeypatch):
    mod = types.ModuleType("fake_scripted")
    mod.per_row = lambda o: int(o[2] + 0.5 * o[3] > 0)  # type: ignore[attr-defined]
    mod.out_of_range = lambda o: np.full(len(o), 7)  # type: ignore[attr-defined]
    mod.not_callable = 3  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fake_scripted", mod)
    return mod


def test_scripted_per_row_callable_falls_back_to_rows(fake_module) -> None:
    batched = load_expert("alice_il.experts.scripted:cartpole", "CartPole-v1")
    per_row = load_expert("fake_scripted:per_row", "CartPole-v1")
    obs = random_obs("CartPole-v1", 4)  # n == obs_dim: a batch call would return a row
    np.testing.assert_array_equal(per_row.label(obs), batched.label(obs))


def test_bad_scripted_experts(fake_module) -> None:
    with pytest.raises(ExpertError, match="not actions in 0..1"):
        load_expert("fake_scripted:out_of_range", "CartPole-v1")
    with pytest.raises(ExpertError, match="not a callable"):
        load_expert("fake_scripted:not_callable", "CartPole-v1")
    with pytest.raises(ExpertError, match="cannot import"):
        load_expert("no_such_module_xyz:f", "CartPole-v1")


def test_unknown_spec_lists_the_forms(tmp_path) -> None:
    with pytest.raises(ExpertError, match="unknown expert spec 'best-expert'.*module:attr"):
        load_expert("best-expert", "CartPole-v1")
    with pytest.raises(ExpertError, match="no card.json"):
        load_expert(str(tmp_path), "CartPole-v1")


# --- recipes, training, cache ---------------------------------------------------------------


def test_recipes_cover_the_benchmark_and_reject_typos() -> None:
    assert set(BENCHMARK) <= set(RECIPES)
    with pytest.raises(ExpertError, match="Did you mean 'n_timesteps'"):
        train_expert("CartPole-v1", recipe={"n_timestep": 10})
    with pytest.raises(ExpertError, match="no training recipe for 'LunarLander-v3'"):
        train_expert("LunarLander-v3")


TINY = {"n_timesteps": 256, "n_envs": 2, "hyperparams": {"n_steps": 64, "batch_size": 64, "n_epochs": 1}}


@pytest.mark.slow
def test_train_expert_caches_and_exports(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    path = train_expert("CartPole-v1", recipe=TINY, eval_episodes=2, progress=False)
    card = json.loads((path / "card.json").read_text())
    assert card["env_steps"] >= 256 and card["sb3_agreement"]["action_match"] == 1.0
    assert card["recipe"]["n_timesteps"] == 256 and card["versions"]["stable_baselines3"]
    t = time.perf_counter()
    again = train_expert(
        "CartPole-v1", recipe=TINY, eval_episodes=2, progress=False, out_dir=tmp_path / "out"
    )
    assert time.perf_counter() - t < 2.0 and again == tmp_path / "out"
    expert = load_expert(str(again), "CartPole-v1")
    assert isinstance(expert, Expert) and expert.id == card["id"]
    other_seed = train_expert("CartPole-v1", recipe=TINY, eval_episodes=2, progress=False, seed=1)
    assert other_seed != path


@pytest.mark.slow
def test_training_resumes_from_checkpoint(tmp_path, monkeypatch, capsys) -> None:
    from alice_il.experts import _sb3
    from alice_il.experts.training.recipes import resolve_recipe
    from alice_il.experts.training.train import cache_key

    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    recipe = {**resolve_recipe("CartPole-v1", TINY), "seed": 0}
    key = cache_key("CartPole-v1", recipe, 0, 2)
    ckpt = tmp_path / "data" / "experts" / f"CartPole-v1-{key}" / "checkpoint"
    model = _sb3.new_model("CartPole-v1", recipe, 0)
    _sb3.learn(model, 128, _sb3.Leg(ckpt, 0.0, False, "part"))
    _sb3.save_checkpoint(model, ckpt, 1.0)
    with pytest.raises(ExpertError, match="model.zip loads by unpickling.*--trust-pickle"):
        train_expert("CartPole-v1", recipe=TINY, eval_episodes=2, progress=False)  # a pickled checkpoint needs consent
    path = train_expert("CartPole-v1", recipe=TINY, eval_episodes=2, progress=False, trust_pickle=True)
    assert "resuming CartPole-v1 from checkpoint" in capsys.readouterr().out
    card = json.loads((path / "card.json").read_text())
    assert card["env_steps"] >= 256 and card["train_wall_s"] >= 1.0
    # the final checkpoint is kept, at the exported model's step count, so a longer recipe can resume
    assert json.loads((ckpt / "meta.json").read_text())["num_timesteps"] == card["env_steps"]


def test_the_committed_resume_checkpoint_is_where_train_expert_looks() -> None:
    """resume/experts/ (outside the package) holds the CrossQ Walker2d run's state, found by
    ``resume_dir`` and named by the recipe ``CROSSQ_WALKER2D`` resolves to."""
    import alice_il
    from alice_il.experts.training.recipes import CROSSQ_WALKER2D, resolve_recipe
    from alice_il.experts.training.train import resume_dir

    ckpt = resume_dir("Walker2d-v5")
    assert Path(alice_il.__file__).resolve().parent not in ckpt.parents and (ckpt / "state.safetensors").stat().st_size > 1_000_000
    meta = json.loads((ckpt / "meta.json").read_text())
    assert meta["recipe"] == resolve_recipe("Walker2d-v5", CROSSQ_WALKER2D) and meta["num_timesteps"] == 600_000


def test_sbx_recipes_resolve_and_need_the_train_extra(tmp_path, monkeypatch) -> None:
    from alice_il.experts.training.recipes import CANDIDATES, resolve_recipe
    from alice_il.experts.training.train import cache_key, is_sbx, library_versions

    for env_id, rec in CANDIDATES.items():
        r = resolve_recipe(env_id, rec)
        assert is_sbx(r) and r["algo"] in ("sbx_crossq", "sbx_td3")
    # SB3-only recipes keep their version keys (and so their cache keys)
    assert set(library_versions(resolve_recipe("Hopper-v5"))) == {"torch", "gymnasium", "stable_baselines3"}
    if importlib.util.find_spec("sbx") is None:
        monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path))
        with pytest.raises(ExpertError, match=r"\[train\]"):
            train_expert("Walker2d-v5", recipe=CANDIDATES["Walker2d-v5"], progress=False)
    else:
        r = resolve_recipe("Walker2d-v5", CANDIDATES["Walker2d-v5"])
        assert "sbx-rl" in library_versions(r) and cache_key("Walker2d-v5", r, 0, 50)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sbx_td3", "sbx_sac"])
def test_sbx_td3_and_sac_actors_export(algo) -> None:
    """SAC and TD3 keep the actor's parameters under flax's "params" key (CrossQ does not); the
    exported actor still matches SBX's deterministic predict."""
    pytest.importorskip("sbx")
    from alice_il.experts.core import mlp_forward
    from alice_il.experts.training import _sbx
    from alice_il.experts.training.recipes import resolve_recipe

    rec = resolve_recipe("Pendulum-v1", {
        "algo": algo, "n_timesteps": 300,
        "hyperparams": {"learning_starts": 100, "buffer_size": 1000},
        "policy_kwargs": {"net_arch": [16, 16]},
    })
    model = _sbx.new_model("Pendulum-v1", rec, 0)
    model.learn(300)
    tensors, network, obs_norm = _sbx.export_policy(model)
    obs = random_obs("Pendulum-v1", 64)
    assert network["sizes"] == [3, 16, 16, 1]
    assert _sbx.agreement(model, mlp_forward(tensors, network, obs_norm), obs)["max_abs_diff"] < 1e-4


@pytest.mark.slow
def test_sbx_checkpoint_round_trip_and_folded_export(tmp_path) -> None:
    """A pickle-free SBX checkpoint restores the learner exactly; the exported actor (CrossQ's
    batch renormalisation folded into its linear layers) matches SBX's deterministic predict."""
    pytest.importorskip("sbx")
    from safetensors.numpy import load_file

    from alice_il.experts import _sb3
    from alice_il.experts.core import mlp_forward
    from alice_il.experts.training import _sbx
    from alice_il.experts.training.recipes import resolve_recipe

    rec = resolve_recipe("Pendulum-v1", {
        "algo": "sbx_crossq", "n_timesteps": 600,
        "hyperparams": {"learning_starts": 100, "buffer_size": 1000, "policy_delay": 3},
        "policy_kwargs": {"net_arch": {"pi": [32, 32], "qf": [32, 32]}},
    })
    model = _sbx.new_model("Pendulum-v1", rec, 0)
    _sb3.learn(model, 600, _sb3.Leg(tmp_path / "ckpt", 0.0, False, "x", save=_sbx.save_checkpoint))
    _sbx.save_checkpoint(model, tmp_path / "ckpt", 1.0)
    again, wall, refill = _sbx.resume_or_new("Pendulum-v1", rec, 0, tmp_path / "ckpt")
    assert wall == 1.0 and refill == 0 and again.num_timesteps == model.num_timesteps
    saved = load_file(str(tmp_path / "ckpt" / _sbx.STATE))
    assert all(np.array_equal(saved[k], v) for k, v in _sbx.state_tensors(again).items())
    assert again.replay_buffer.pos == model.replay_buffer.pos
    obs = random_obs("Pendulum-v1", 64)
    assert np.allclose(again.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    tensors, network, obs_norm = _sbx.export_policy(model)
    assert "folded" in network and _sbx.agreement(model, mlp_forward(tensors, network, obs_norm), obs)["max_abs_diff"] < 1e-4
    # without the replay buffer, a resumed run first refills it (no gradient steps)
    (tmp_path / "ckpt" / _sbx.REPLAY).unlink()
    assert _sbx.resume_or_new("Pendulum-v1", rec, 0, tmp_path / "ckpt")[2] > 0
