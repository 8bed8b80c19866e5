"""``load_expert``: one entry point for every way of naming an expert."""

from __future__ import annotations

import hashlib
import importlib
import os
import re
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

from alice_il.envs import Space, make, space_of
from alice_il.experts.core import Expert, ExpertError, Forward, mlp_forward
from alice_il.experts.exported import CARD, load_exported

ZOO = Path(__file__).parent / "zoo"
_MODULE_ATTR = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")
SPEC_FORMS = (
    "None or 'zoo' (the shipped expert), a directory with card.json (an exported expert), "
    "a path to an SB3 .zip, or 'module:attr' naming a scripted expert (a callable on observation batches)"
)


def shipped_experts() -> list[str]:
    """Env ids with an expert committed in the package (``alice_il/experts/zoo/<env_id>/``; a
    namespaced id such as ``alice_il/AntNoContact-v5`` is a nested directory)."""
    return sorted(p.parent.relative_to(ZOO).as_posix() for p in ZOO.glob(f"**/{CARD}"))


def load_expert(spec: str | os.PathLike[str] | None, env_id: str) -> Expert:
    """The expert named by ``spec`` for ``env_id``; forms: see ``SPEC_FORMS``.

    Raises ``ExpertError`` with the problem and the fix (unknown spec, missing shipped expert,
    spaces that do not match the env, a scripted expert that does not return actions).
    """
    spec = None if spec is None else os.fspath(spec)
    env = make(env_id)
    try:
        space = space_of(env)
        if spec is None or spec == "zoo":
            return _load_shipped(env_id, space)
        path = Path(spec)
        if path.is_dir():
            if not (path / CARD).exists():
                raise ExpertError(
                    f"expert directory {path} has no {CARD}; pass a directory written by train_expert"
                )
            return load_exported(path, env_id, space)
        if spec.endswith(".zip"):
            return _load_zip(path, env_id, env, space)
        if _MODULE_ATTR.fullmatch(spec):
            return _load_scripted(spec, env_id, env, space)
        raise ExpertError(f"unknown expert spec {spec!r} (no such directory or .zip); use {SPEC_FORMS}")
    finally:
        env.close()


def _load_shipped(env_id: str, space: Space) -> Expert:
    path = ZOO / env_id
    if not (path / CARD).exists():
        shipped = ", ".join(shipped_experts()) or "none"
        raise ExpertError(
            f"no shipped expert for {env_id} (shipped: {shipped}); train one with "
            f"`alice-il expert train {env_id}` and pass its directory as the expert"
        )
    return load_exported(path, env_id, space)


def _load_zip(path: Path, env_id: str, env: gym.Env, space: Space) -> Expert:
    if not path.is_file():
        raise ExpertError(f"SB3 model {path} does not exist; check the path")
    from alice_il.experts import _sb3  # SB3 only for .zip experts

    algo, model = _sb3.load_zip(path)
    _sb3.check_spaces(model, env, path, env_id)
    vn_path = _sb3.find_vecnormalize(path)
    vecnorm = _sb3.load_vecnormalize(vn_path) if vn_path is not None else None
    try:
        tensors, network, obs_norm = _sb3.export_policy(model, vecnorm)
        forward, how = mlp_forward(tensors, network, obs_norm), "exported"
    except ExpertError:  # an architecture we cannot export: use SB3's predict
        forward, how = _sb3.sb3_forward(model, vecnorm), "sb3-predict"
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    card = {
        "kind": "sb3-zip",
        "env_id": env_id,
        "path": str(path),
        "algo": algo,
        "sha256": digest,
        "vecnormalize": str(vn_path) if vn_path else None,
        "forward": how,
    }
    return Expert(env_id, digest[:12], card, space, _forward=forward)


def _load_scripted(spec: str, env_id: str, env: gym.Env, space: Space) -> Expert:
    module_name, attr = spec.split(":")
    try:
        obj: object = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise ExpertError(
            f"cannot import scripted expert {spec!r}: {e}; check the module path and name"
        ) from e
    if not callable(obj):
        raise ExpertError(f"scripted expert {spec!r} is a {type(obj).__name__}, not a callable")
    forward = _scripted_forward(obj, spec, space, _probe(env, space))
    card = {"kind": "scripted", "env_id": env_id, "spec": spec}
    return Expert(env_id, hashlib.sha256(spec.encode()).hexdigest()[:12], card, space, _forward=forward)


def _probe(env: gym.Env, space: Space) -> np.ndarray:
    """A few start observations; the count differs from the observation size so a per-row
    function called on a batch cannot return a plausible-looking shape by accident."""
    n = int(np.prod(space.obs_shape)) + 1
    return np.stack([np.asarray(env.reset(seed=i)[0], dtype=np.float32) for i in range(n)])


def _call_rows(fn: Callable[..., object], obs: np.ndarray, space: Space) -> np.ndarray:
    return np.stack([np.asarray(fn(o)).reshape(space.act_shape) for o in obs])


def _scripted_forward(fn: Callable[..., object], spec: str, space: Space, probe: np.ndarray) -> Forward:
    """Batched if ``fn`` answers a batch with one action per row, else called row by row."""
    try:
        batched = np.asarray(fn(probe)).shape == (len(probe), *space.act_shape)
    except Exception:  # a per-row function: fall back to calling it on each row
        batched = False

    def forward(obs: np.ndarray) -> np.ndarray:
        return np.asarray(fn(obs)) if batched else _call_rows(fn, obs, space)

    try:
        acts = forward(probe)
    except Exception as e:
        raise ExpertError(
            f"scripted expert {spec!r} failed on observations of shape {probe.shape[1:]}: {e!r}; "
            "it must map a batch (n, obs_dim) or a single observation to actions"
        ) from e
    if space.discrete and not (
        np.all(acts == np.round(acts)) and acts.min() >= 0 and acts.max() < space.n_actions
    ):
        raise ExpertError(
            f"scripted expert {spec!r} returned {acts.tolist()}, not actions in 0..{space.n_actions - 1}"
        )
    return forward
