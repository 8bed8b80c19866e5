"""Everything that touches SBX (Stable-Baselines-Jax, ``pip install alice-il[train]``): training
helpers, pickle-free checkpoints and export of the actor to the exported format.

Imported lazily (only by ``train_expert`` for a recipe whose ``algo`` starts with ``sbx_``).

Checkpoint layout (a directory, no pickle):

* ``state.safetensors``: every train state of the learner (actor and critic parameters, their
  batch statistics, target parameters, optimizer states, the entropy coefficient and its
  optimizer state), flattened to ``<state>/<path>`` keys, plus the JAX random keys ``rng/*``.
* ``replay.npz`` (optional; local checkpoints only): the filled part of the replay buffer, read
  back with ``allow_pickle=False``. Without it a resumed run first refills the buffer with the
  current policy for ``refill`` env steps (no gradient steps), then trains on.
* ``meta.json`` (written last: it marks the checkpoint complete): env steps, gradient steps,
  episodes, wall time, the recent training-episode returns, the cache key and the library versions.
"""

from __future__ import annotations

import collections
import importlib.metadata
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from flax import serialization, traverse_util
from safetensors.numpy import load_file, save_file
from sbx import SAC, TD3, TQC, CrossQ
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv

from alice_il.envs import make
from alice_il.experts.core import ExpertError, Forward
from alice_il.utils import atomic_path, atomic_write_text

ALGOS: dict[str, Any] = {"sbx_sac": SAC, "sbx_tqc": TQC, "sbx_crossq": CrossQ, "sbx_td3": TD3}
STATE_NAMES = ("actor_state", "qf_state", "ent_coef_state")
STATE, REPLAY, META = "state.safetensors", "replay.npz", "meta.json"
REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def versions() -> dict[str, str]:
    return {name: importlib.metadata.version(name) for name in ("sbx-rl", "jax", "flax", "optax")}


# ---------------------------------------------------------------------------------------------
# A new model from a recipe


def _activation(name: str) -> Any:
    import flax.linen as nn

    known = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu, "gelu": nn.gelu, "silu": nn.silu}
    if name not in known:
        raise ExpertError(f"unknown activation_fn {name!r} for an sbx recipe; choose one of {', '.join(known)}")
    return known[name]


def new_model(env_id: str, recipe: dict[str, Any], seed: int) -> Any:
    if recipe["normalize"]:
        raise ExpertError("normalize: true is not supported for sbx recipes (no VecNormalize export)")
    if int(recipe["n_envs"]) != 1:
        raise ExpertError("sbx recipes train with n_envs: 1")
    venv = make_venv(env_id, seed)
    hp = dict(recipe["hyperparams"])
    kind, std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if kind is not None:
        if kind != "normal":
            raise ExpertError(f"unknown noise_type {kind!r}; only 'normal' is supported")
        n = int(np.prod(venv.action_space.shape or (1,)))
        hp["action_noise"] = NormalActionNoise(np.zeros(n), float(std or 0.1) * np.ones(n))
    elif std is not None:
        raise ExpertError("recipe has noise_std but no noise_type; add noise_type: 'normal'")
    if any(isinstance(v, str) and v.startswith("lin_") for v in hp.values()):
        raise ExpertError("lin_X schedules are not supported for sbx recipes")
    pk = dict(recipe["policy_kwargs"])
    if "activation_fn" in pk:
        pk["activation_fn"] = _activation(pk["activation_fn"])
    try:
        return ALGOS[recipe["algo"]]("MlpPolicy", venv, seed=seed, verbose=0, policy_kwargs=pk, **hp)
    except TypeError as e:
        raise ExpertError(f"bad hyperparameters for {recipe['algo']}: {e}") from e


def make_venv(env_id: str, seed: int) -> VecEnv:
    return make_vec_env(lambda: make(env_id), n_envs=1, seed=seed)


# ---------------------------------------------------------------------------------------------
# Pickle-free checkpoints


def _states(model: Any) -> dict[str, Any]:
    out = {}
    for name in STATE_NAMES:
        owner = model if name == "ent_coef_state" else model.policy
        if getattr(owner, name, None) is not None:
            out[name] = getattr(owner, name)
    return out


def _flat(tree: Any) -> dict[str, Any]:
    return traverse_util.flatten_dict(serialization.to_state_dict(tree), keep_empty_nodes=True, sep="/")


def state_tensors(model: Any) -> dict[str, np.ndarray]:
    """Every train state of ``model`` and its random keys as flat numpy arrays."""
    tensors: dict[str, np.ndarray] = {}
    for name, state in _states(model).items():
        for k, v in _flat(state).items():
            if v is not traverse_util.empty_node:
                tensors[f"{name}/{k}"] = np.ascontiguousarray(np.asarray(v))
    for name, key in (("model", model.key), ("policy", model.policy.key), ("noise", model.policy.noise_key)):
        tensors[f"rng/{name}"] = np.asarray(key)
    return tensors


def load_state_tensors(model: Any, tensors: dict[str, np.ndarray]) -> None:
    """Put ``state_tensors`` output back into a freshly built ``model`` of the same recipe."""
    import jax.numpy as jnp

    states = _states(model)
    used = set()
    for name, state in states.items():
        flat = _flat(state)
        restored: dict[Any, Any] = {}
        for k, v in flat.items():
            if v is traverse_util.empty_node:
                restored[k] = v
                continue
            key = f"{name}/{k}"
            if key not in tensors:
                raise ExpertError(f"checkpoint has no tensor {key!r}; it was written by another recipe or version")
            t = tensors[key]
            if t.size != np.size(v) or (np.ndim(v) and t.shape != np.shape(v)):
                raise ExpertError(f"checkpoint tensor {key!r} has shape {t.shape}, the model {np.shape(v)}")
            t = t.reshape(np.shape(v))  # safetensors stores 0-d arrays as shape (1,)
            restored[k] = jnp.asarray(t, dtype=np.asarray(v).dtype) if np.ndim(v) or hasattr(v, "dtype") else t.item()
            used.add(key)
        new = serialization.from_state_dict(state, traverse_util.unflatten_dict(restored, sep="/"))
        owner = model if name == "ent_coef_state" else model.policy
        setattr(owner, name, new)
    extra = {k for k in tensors if not k.startswith("rng/")} - used
    if extra:
        raise ExpertError(f"checkpoint has tensors the model does not: {sorted(extra)[:5]}")
    model.key = jnp.asarray(tensors["rng/model"])
    model.policy.key = jnp.asarray(tensors["rng/policy"])
    model.policy.noise_key = jnp.asarray(tensors["rng/noise"])


def save_checkpoint(
    model: Any, ckpt: Path, wall_s: float, replay: bool = True, extra: dict[str, Any] | None = None
) -> None:
    """State, (optionally) the replay buffer, then ``meta.json`` (marks the checkpoint complete)."""
    ckpt = Path(ckpt)
    ckpt.mkdir(parents=True, exist_ok=True)
    (ckpt / META).unlink(missing_ok=True)  # incomplete until the new meta is written
    with atomic_path(ckpt / STATE) as tmp:
        save_file(state_tensors(model), str(tmp))
    buf = model.replay_buffer
    if replay:
        upto = buf.buffer_size if buf.full else buf.pos
        with atomic_path(ckpt / REPLAY) as tmp, open(tmp, "wb") as f:
            np.savez(f, pos=np.asarray(buf.pos), full=np.asarray(buf.full),
                     **{name: getattr(buf, name)[:upto] for name in REPLAY_FIELDS})
    else:
        (ckpt / REPLAY).unlink(missing_ok=True)
    meta = {
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "wall_s": float(wall_s),
        "recent_episodes": [
            {"r": float(e["r"]), "l": int(e["l"])} for e in (model.ep_info_buffer or [])
        ],
        "replay": replay,
        "versions": versions(),
        **(extra or {}),
    }
    atomic_write_text(ckpt / META, json.dumps(meta, indent=1))


def resume_or_new(
    env_id: str, recipe: dict[str, Any], seed: int, ckpt: Path
) -> tuple[Any, float, int]:
    """The checkpointed model, its wall time so far and the env steps still to refill its replay
    buffer (0 when the buffer was restored); or a fresh model, 0 and 0."""
    if not (ckpt / META).exists():
        return new_model(env_id, recipe, seed), 0.0, 0
    meta = json.loads((ckpt / META).read_text())
    steps = int(meta["num_timesteps"])
    model = new_model(env_id, recipe, seed + steps)
    load_state_tensors(model, load_file(str(ckpt / STATE)))
    model.num_timesteps = steps
    model._n_updates = int(meta["n_updates"])
    model._episode_num = int(meta["episode_num"])
    model.ep_info_buffer = collections.deque(meta["recent_episodes"], maxlen=model._stats_window_size)
    model.ep_success_buffer = collections.deque(maxlen=model._stats_window_size)
    refill = 0
    if (ckpt / REPLAY).exists():
        buf = model.replay_buffer
        with np.load(ckpt / REPLAY, allow_pickle=False) as z:
            for name in REPLAY_FIELDS:
                arr = z[name]
                getattr(buf, name)[: len(arr)] = arr
            buf.pos, buf.full = int(z["pos"]), bool(z["full"])
    else:
        refill = max(int(recipe["hyperparams"].get("learning_starts", 100)), 10_000)
    print(f"resuming {env_id} from checkpoint at {steps} steps" + (f", refilling {refill} steps" if refill else ""))
    return model, float(meta["wall_s"]), refill


# ---------------------------------------------------------------------------------------------
# Export: the deterministic actor as plain layers (batch renormalisation folded in)


def _np(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def export_policy(model: Any) -> tuple[dict[str, torch.Tensor], dict[str, Any], None]:
    """Tensors and ``network`` card entry of the deterministic actor: ``tanh(mean)`` rescaled to
    the bounds for SAC/TQC/CrossQ (the mode of the squashed Gaussian), ``tanh`` of the last layer
    for TD3. CrossQ's batch renormalisation layers use their running statistics at inference, an
    affine map, which is folded (in float64) into the following linear layer."""
    policy = model.policy
    params = policy.actor_state.params
    if set(params) == {"params"}:  # SAC and TD3 keep flax's variables dict; CrossQ the bare tree
        params = params["params"]
    net_arch = list(policy.net_arch_pi if hasattr(policy, "net_arch_pi") else policy.net_arch)
    if getattr(policy, "activation_fn", None) is not None:
        import flax.linen as nn

        names = {nn.relu: "relu", nn.tanh: "tanh", nn.elu: "elu", nn.gelu: "gelu", nn.silu: "silu"}
        if policy.activation_fn not in names:
            raise ExpertError(f"cannot export activation {policy.activation_fn}")
        activation = names[policy.activation_fn]
    else:
        activation = "relu"
    n = len(net_arch) + 1  # hidden layers + the mean (SAC family) or output (TD3) layer
    bn = bool(getattr(policy, "batch_norm_actor", False)) and isinstance(model, CrossQ)
    stats: Any = getattr(policy.actor_state, "batch_stats", None)
    extra = [k for k in params if k.startswith("Dense_") and int(k[6:]) > n] + [
        k for k in params if not k.startswith(("Dense_", "BatchRenorm_"))
    ]
    if extra:
        raise ExpertError(f"cannot export actor modules {extra}; only MLP actors (net_arch {net_arch})")
    tensors: dict[str, torch.Tensor] = {}
    for i in range(n):
        w, b = _np(params[f"Dense_{i}"]["kernel"]), _np(params[f"Dense_{i}"]["bias"])  # w: (in, out)
        if bn:
            br, st = params[f"BatchRenorm_{i}"], stats[f"BatchRenorm_{i}"]
            s = _np(br["scale"]) / np.sqrt(_np(st["var"]) + 1e-3)  # flax BatchRenorm epsilon 0.001
            shift = _np(br["bias"]) - _np(st["mean"]) * s
            b = b + shift @ w
            w = s[:, None] * w
        tensors[f"layers.{i}.weight"] = torch.as_tensor(w.T, dtype=torch.float32).contiguous()
        tensors[f"layers.{i}.bias"] = torch.as_tensor(b, dtype=torch.float32)
    space = model.action_space
    assert isinstance(space, gym.spaces.Box)
    tensors["action_low"] = torch.as_tensor(space.low, dtype=torch.float32)
    tensors["action_high"] = torch.as_tensor(space.high, dtype=torch.float32)
    sizes = [int(tensors["layers.0.weight"].shape[1])] + [int(tensors[f"layers.{i}.bias"].shape[0]) for i in range(n)]
    order = " -> ".join(
        ["obs"] + [f"layers.{i}" + (f" -> {activation}" if i < n - 1 else "") for i in range(n)] + ["tanh_rescale"]
    )
    network = {"activation": activation, "n_layers": n, "sizes": sizes, "head": "tanh_rescale", "layer_order": order}
    if bn:
        network["folded"] = "batch renormalisation (running statistics, epsilon 1e-3) folded into the next layer"
    return tensors, network, None


def agreement(model: Any, ours: Forward, obs: np.ndarray) -> dict[str, Any]:
    """How closely the exported forward pass matches SBX's deterministic ``predict`` on ``obs``."""
    theirs = np.asarray(model.predict(obs, deterministic=True)[0]).reshape(len(obs), -1)
    diff = np.abs(theirs - ours(obs).reshape(len(obs), -1))
    return {"n_obs": len(obs), "max_abs_diff": float(diff.max()), "against": "sbx predict(deterministic=True)"}
