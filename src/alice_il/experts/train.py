"""``train_expert``: train with SB3 from a recipe, export, evaluate, cache on disk."""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import platform
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alice_il.envs import make, space_of
from alice_il.experts.core import Expert, ExpertError, evaluate, mlp_forward
from alice_il.experts.exported import (
    CARD,
    FORMAT,
    FORMAT_VERSION,
    WEIGHTS,
    expert_id,
    write_card,
    write_weights,
)
from alice_il.experts.recipes import resolve_recipe
from alice_il.utils import atomic_path, data_dir, stable_hash

EVAL_SEED = 10_000  # evaluation episode i resets with EVAL_SEED + i (training seeds are small ints)


def library_versions() -> dict[str, str]:
    """Versions that can change a trained expert (part of the cache key); read without importing SB3."""
    return {
        "torch": torch.__version__,
        "gymnasium": importlib.metadata.version("gymnasium"),
        "stable_baselines3": importlib.metadata.version("stable-baselines3"),
    }


def cache_key(env_id: str, recipe: dict[str, Any], seed: int, eval_episodes: int) -> str:
    return stable_hash(
        {
            "recipe": recipe,
            "env_id": env_id,
            "seed": seed,
            "versions": library_versions(),
            "eval": eval_episodes,
        }
    )


def _safe_name(env_id: str) -> str:
    return env_id.replace(":", "_").replace("/", "_")


def train_expert(
    env_id: str,
    *,
    seed: int | None = None,
    out_dir: Path | None = None,
    progress: bool = True,
    recipe: dict[str, Any] | None = None,
    eval_episodes: int = 50,
) -> Path:
    """Train (or fetch from the cache) the expert for ``env_id``; return its exported directory.

    ``seed`` defaults to the recipe's seed (the one the shipped expert used). ``recipe``
    overrides top-level keys of ``RECIPES[env_id]`` (or is a full recipe for another env).
    The expert is cached in ``data_dir()/experts/<env_id>-<hash>/``, the hash covering the recipe,
    env id, seed, evaluation episodes and torch/gymnasium/SB3 versions; if its ``card.json``
    exists it is returned at once. An interrupted run resumes from its last checkpoint there.
    With ``out_dir`` the exported files are also copied to ``out_dir`` (e.g. the shipped zoo).
    """
    try:
        rec = resolve_recipe(env_id, recipe)
    except ValueError as e:
        raise ExpertError(str(e)) from e
    rec["seed"] = int(rec["seed"] if seed is None else seed)
    key = cache_key(env_id, rec, rec["seed"], eval_episodes)
    cache = data_dir() / "experts" / f"{_safe_name(env_id)}-{key}"
    if not (cache / CARD).exists():
        _train_into(cache, env_id, rec, key, progress, eval_episodes)
    if out_dir is None:
        return cache
    out_dir = Path(out_dir)
    for name in (WEIGHTS, CARD):  # card last: it marks the copy complete
        with atomic_path(out_dir / name) as tmp:
            shutil.copyfile(cache / name, tmp)
    return out_dir


def _train_into(
    cache: Path, env_id: str, recipe: dict[str, Any], key: str, progress: bool, eval_episodes: int
) -> None:
    from alice_il.experts import _sb3  # SB3 only when training

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        ckpt = cache / "checkpoint"
        model, wall_before = _sb3.resume_or_new(env_id, recipe, recipe["seed"], ckpt)
        wall_s = _sb3.learn(model, int(recipe["n_timesteps"]), ckpt, wall_before, progress, desc=env_id)
        # SB3's own objects (model.zip, vecnormalize.pkl), for users who want them
        _sb3.save_checkpoint(model, cache / "sb3", wall_s, replay=False)
        card = export_model(
            model,
            cache,
            env_id=env_id,
            recipe=recipe,
            eval_episodes=eval_episodes,
            wall_s=wall_s,
            cache_key=key,
        )
        # keep a final checkpoint (with the replay buffer): a recipe with more steps can resume
        # from it (copy it into the new cache directory) instead of retraining from scratch
        _sb3.save_checkpoint(model, ckpt, wall_s)
        summary = ("env_id", "return_mean", "return_std", "train_wall_s", "env_steps")
        print(json.dumps({k: card[k] for k in summary}))
    finally:
        torch.set_num_threads(threads)


def export_model(
    model: Any,
    out_dir: Path,
    *,
    env_id: str,
    recipe: dict[str, Any] | None = None,
    eval_episodes: int = 50,
    wall_s: float | None = None,
    cache_key: str | None = None,
) -> dict[str, Any]:
    """Export an SB3 model trained on ``env_id`` to ``out_dir`` (weights.safetensors + card.json).

    The card's return is measured on the *exported* forward pass over ``eval_episodes``
    deterministic episodes, and its agreement with SB3's ``predict`` is recorded. Returns the card.
    """
    from alice_il.experts import _sb3

    out_dir = Path(out_dir)
    env = make(env_id)
    space = space_of(env)
    env.close()
    tensors, network, obs_norm = _sb3.export_policy(model, model.get_vec_normalize_env())
    forward = mlp_forward(tensors, network, obs_norm)
    visited: list[np.ndarray] = []
    returns, lengths = evaluate(
        Expert(env_id, "", {}, space, _forward=forward), eval_episodes, EVAL_SEED, visited
    )
    probe = _probe_obs(np.concatenate(visited), np.random.default_rng(0))
    agree = _sb3.agreement(model, forward, probe, space.discrete)
    sha = write_weights(out_dir, tensors)
    card = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": "exported",
        "id": expert_id(sha, recipe, env_id),
        "env_id": env_id,
        "algo": type(model).__name__.lower(),
        "network": network,
        "obs_norm": obs_norm,
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "eval": {
            "episodes": eval_episodes,
            "seed": EVAL_SEED,
            "policy": "exported forward pass, deterministic",
            "returns": [round(float(r), 3) for r in returns],
            "length_mean": float(lengths.mean()),
        },
        "sb3_agreement": agree,
        "recipe": recipe,
        "seed": recipe["seed"] if recipe else None,
        "versions": {**library_versions(), "numpy": np.__version__, "python": platform.python_version()},
        "train_wall_s": None if wall_s is None else round(wall_s, 1),
        "env_steps": int(model.num_timesteps),
        "weights_sha256": sha,
        "cache_key": cache_key,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    write_card(out_dir, card)
    return card


def _probe_obs(visited: np.ndarray, rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    """Visited states plus as many Gaussian perturbations of them (off-distribution inputs)."""
    visited = visited[rng.choice(len(visited), size=min(n, len(visited)), replace=False)]
    noise = rng.normal(size=visited.shape) * (visited.std(axis=0) + 1e-3)
    return np.concatenate([visited, visited + noise]).astype(np.float32)
