"""``load_expert``: one entry point for every way of naming an expert."""

from __future__ import annotations

import hashlib
import importlib
import os
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from alice_il.envs import Space, check_env, make, space_of
from alice_il.experts.core import Expert, ExpertError, Forward, mlp_forward
from alice_il.experts.exported import load_exported
from alice_il.experts.spec import CARD, SPEC_FORMS, check_spec, check_zip_files, split_spec
from alice_il.types import action_problem

ZOO = Path(__file__).parent / "zoo"
#: Files trusted to be unpickled (absolute paths, separated by ``os.pathsep``), read by every
#: consent check: ``trust_pickle()`` (the CLI's ``--trust-pickle``) adds to it, which is how the
#: consent reaches the worker processes a run starts; setting it yourself grants the same consent.
TRUST_ENV = "ALICE_IL_TRUST_PICKLE"


def trust_pickle(*paths: str | os.PathLike[str]) -> None:
    """Allow these SB3 ``.zip`` / ``vecnormalize.pkl`` files to be unpickled by ``load_expert``,
    in this process and in the worker processes it starts (``bench --workers``); the CLI's
    ``--trust-pickle``. Unpickling runs whatever code the file holds: trust only your own files."""
    trusted = _trusted() | {str(Path(p).resolve()) for p in paths}
    os.environ[TRUST_ENV] = os.pathsep.join(sorted(trusted))


def _trusted() -> set[str]:
    """The trusted files, resolved (a relative entry is taken from the current directory)."""
    return {str(Path(p).resolve()) for p in os.environ.get(TRUST_ENV, "").split(os.pathsep) if p}


def shipped_experts() -> list[str]:
    """Env ids with an expert committed in the package (``alice_il/experts/zoo/<env_id>/``; a
    namespaced id such as ``alice_il/AntNoContact-v5`` is a nested directory)."""
    return sorted(p.parent.relative_to(ZOO).as_posix() for p in ZOO.glob(f"**/{CARD}"))


def load_expert(
    spec: str | os.PathLike[str] | None,
    env_id: str,
    *,
    trust_pickle: bool = False,
    vecnormalize: str | os.PathLike[str] | None = None,
) -> Expert:
    """The expert named by ``spec`` for ``env_id``; forms: see ``SPEC_FORMS``.

    An SB3 ``.zip`` loads by unpickling, which can run arbitrary code, so it is refused unless
    ``trust_pickle=True`` (or the file was passed to ``trust_pickle()``), as PyTorch's
    ``weights_only`` / Hugging Face's ``trust_remote_code``. VecNormalize statistics are applied
    only when named: ``vecnormalize=PATH`` or the spec ``"MODEL.zip::PATH.pkl"`` (also pickle, also
    needing trust); a ``vecnormalize.pkl`` lying beside the zip is never loaded on its own.

    Every expert is checked on a probe batch of the env's observations (finite actions valid for
    the env). Raises ``ExpertError`` with the problem and the fix (unknown spec, missing shipped
    expert, spaces that do not match the env, a card that does not match its weights, an expert
    that does not return actions, an untrusted pickle).
    """
    if spec is not None and not isinstance(spec, str | os.PathLike):
        raise ExpertError(f"expert spec must be None, a string or a path, got {spec!r} ({type(spec).__name__}); use {SPEC_FORMS}")
    spec = None if spec is None else os.fspath(spec)
    env = make(env_id)
    try:
        space = space_of(env)
        probe = _probe(env, env_id, space)
        expert = _load(spec, env_id, env, space, probe, trust_pickle, vecnormalize)
        _check_probe(expert, spec, probe)
        return expert
    finally:
        env.close()


def _load(spec: str | None, env_id: str, env: gym.Env, space: Space, probe: np.ndarray, trust: bool,
          vecnormalize: str | os.PathLike[str] | None) -> Expert:
    if spec is None or spec == "zoo":
        return _load_shipped(env_id, space)
    check_spec(spec, vecnormalize)  # a directory with its card, a .zip that exists, or module:attr
    model, vn = split_spec(spec)
    if vecnormalize is not None:
        vn = os.fspath(vecnormalize)
    path = Path(model)
    if path.is_dir():
        return load_exported(path, env_id, space)
    if model.endswith(".zip"):
        return _load_zip(path, env_id, env, space, trust, None if vn is None else Path(vn))
    return _load_scripted(spec, env_id, space, probe)


def _check_probe(expert: Expert, spec: str | None, probe: np.ndarray) -> None:
    """Refuse an expert whose raw actions on the probe batch are not finite, valid actions."""
    try:
        acts = expert._forward(probe)
    except Exception as e:
        raise ExpertError(
            f"expert {spec or 'zoo'} failed on observations of shape {probe.shape[1:]}: {e!r}; "
            "it must map a batch (n, obs_dim) to actions"
        ) from e
    bad = action_problem(acts, len(probe), expert.space)
    if bad:
        raise ExpertError(f"expert {spec or 'zoo'} returned actions with {bad} on the env's start observations; "
                          "check its weights or its code")


def own_expert_routes(env_id: str) -> str:
    """The routes that work from the CLI, for ``env_id``: train one, export an SB3 model, pass an
    SB3 model or a callable."""
    return (f"train one with `alice-il expert train {env_id} --algo ppo --steps 100000` (any SB3 algorithm: ppo, "
            "a2c, dqn, sac, td3) and pass its directory as --expert DIR; or bring your own: "
            "`--expert model.zip --trust-pickle` (an SB3 model; `alice-il expert export model.zip --env "
            f"{env_id} --trust-pickle --out DIR` makes it pickle-free, then `--expert DIR`) or `--expert module:attr` "
            "(a callable on observation batches)")


def _load_shipped(env_id: str, space: Space) -> Expert:
    registered = env_id.split(":", 1)[-1]  # 'module:Env-vN' names the registered id Env-vN
    path = ZOO / registered
    if not (path / CARD).exists():
        shipped = ", ".join(shipped_experts()) or "none"
        raise ExpertError(f"no shipped expert for {registered} (shipped: {shipped}); {own_expert_routes(env_id)}")
    return load_exported(path, registered, space)


def _untrusted(path: Path, what: str, env_id: str | None = None, *, exporting: bool = False) -> ExpertError:
    if exporting:
        fix = ("pass --trust-pickle (API: export_zip(..., trust_pickle=True)) if you trust this file; the exported "
               "expert is pickle-free and then loads with --expert DIR without it")
    else:
        env = env_id or "ENV"
        fix = ("pass --trust-pickle (API: load_expert(..., trust_pickle=True); suites: trust_pickle = true) if you "
               f"trust this file, or export it once to the pickle-free format: `alice-il expert export {path} --env "
               f"{env} --trust-pickle --out DIR` (with --vecnormalize PATH for its statistics), then pass --expert DIR")
    return ExpertError(f"{what} {path} loads by unpickling, which can run arbitrary code; refusing it without "
                       f"consent: {fix}")


def is_trusted(path: Path, trust: bool) -> bool:
    """Consent to unpickle ``path``: ``trust`` (the caller's ``trust_pickle=True``) or the file
    listed in ``ALICE_IL_TRUST_PICKLE``."""
    return trust or str(path.resolve()) in _trusted()


def open_zip(path: Path, env_id: str, env: gym.Env, trust: bool, vn_path: Path | None, *,
             exporting: bool = False) -> tuple[str, Any, Any]:
    """The SB3 model in ``path`` and its VecNormalize statistics (``vn_path``, or None), after the
    checks every ``.zip`` gets first: regular files that exist, consent to unpickle them
    (``is_trusted``), a zip archive; then the model's spaces against ``env``'s. Returns
    (algorithm name, model, VecNormalize or None)."""
    check_zip_files(path, vn_path, "--vecnormalize" if exporting else "--expert-vecnormalize")
    if not is_trusted(path, trust):
        raise _untrusted(path, "SB3 model", env_id, exporting=exporting)
    if vn_path is not None and not is_trusted(vn_path, trust):
        raise _untrusted(vn_path, "VecNormalize file", env_id, exporting=exporting)
    if not zipfile.is_zipfile(path):
        raise ExpertError(f"SB3 model {path} is not a zip archive; pass a model saved by SB3's model.save()")
    from alice_il.experts import _sb3  # SB3 only for .zip experts

    algo, model = _sb3.load_zip(path)
    _sb3.check_spaces(model, env, path, env_id)
    vecnorm = _sb3.load_vecnormalize(vn_path) if vn_path is not None else None
    return algo, model, vecnorm


def _load_zip(path: Path, env_id: str, env: gym.Env, space: Space, trust: bool, vn_path: Path | None) -> Expert:
    algo, model, vecnorm = open_zip(path, env_id, env, trust, vn_path)
    from alice_il.experts import _sb3

    try:
        tensors, network, obs_norm = _sb3.export_policy(model, vecnorm)
        forward, how = mlp_forward(tensors, network, obs_norm), "exported"
    except ExpertError:  # an architecture we cannot export: use SB3's predict
        forward, how = _sb3.sb3_forward(model, vecnorm), "sb3-predict"
    digest = hashlib.sha256(path.read_bytes() + (vn_path.read_bytes() if vn_path else b"")).hexdigest()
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


def _load_scripted(spec: str, env_id: str, space: Space, probe: np.ndarray) -> Expert:
    module_name, attr = spec.split(":")
    try:
        obj: object = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise ExpertError(
            f"cannot import scripted expert {spec!r}: {e}; check the module path and name"
        ) from e
    except Exception as e:  # the module's own code failed on import
        raise ExpertError(f"importing scripted expert {spec!r} failed: {type(e).__name__}: {e}") from e
    if not callable(obj):
        raise ExpertError(f"scripted expert {spec!r} is a {type(obj).__name__}, not a callable")
    forward = _scripted_forward(obj, spec, space, probe)
    card = {"kind": "scripted", "env_id": env_id, "spec": spec}
    return Expert(env_id, hashlib.sha256(spec.encode()).hexdigest()[:12], card, space, _forward=forward)


def _probe(env: gym.Env, env_id: str, space: Space) -> np.ndarray:
    """A few start observations (checked against the observation space); the count differs from
    the observation size so a per-row function called on a batch cannot return a plausible-looking
    shape by accident."""
    return check_env(env, env_id, resets=int(np.prod(space.obs_shape)) + 1, steps=0)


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
    bad = action_problem(acts, len(probe), space)
    if bad:
        raise ExpertError(f"scripted expert {spec!r} returned actions with {bad}; it must return valid actions for the env")
    return forward
