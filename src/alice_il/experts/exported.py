"""The exported expert format: ``weights.safetensors`` + ``card.json`` (no pickle, no SB3).

``weights.safetensors`` holds the actor only: ``layers.{i}.weight`` / ``layers.{i}.bias``
(float32), ``obs_mean`` / ``obs_var`` (float64, when observations were normalised), and
``action_low`` / ``action_high`` (float32, continuous actions). ``card.json`` describes how to run
them (``network``: activation, n_layers, layer sizes, head; ``obs_norm``) and where they came
from (return mean ± std of the exported forward pass, recipe, seed, library versions, training
time, env steps, agreement with SB3's ``predict``). See docs/guides/experts.md.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from alice_il.envs import Space
from alice_il.experts.core import Expert, ExpertError, _network_problem, check_network, mlp_forward
from alice_il.experts.spec import CARD as CARD  # re-exported: alice_il.experts.exported.CARD
from alice_il.utils import atomic_path, atomic_write_text, load_json, regular_file, stable_hash

FORMAT = "alice-il-expert"
FORMAT_VERSION = 1
WEIGHTS = "weights.safetensors"


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def expert_id(weights_sha256: str, recipe: Any, env_id: str) -> str:
    return stable_hash({"weights_sha256": weights_sha256, "recipe": recipe, "env_id": env_id})


def write_weights(out_dir: Path, tensors: dict[str, torch.Tensor]) -> str:
    """Write ``weights.safetensors`` atomically; return its sha256."""
    with atomic_path(out_dir / WEIGHTS) as tmp:
        save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp))
    return file_sha256(out_dir / WEIGHTS)


def write_card(out_dir: Path, card: dict[str, Any]) -> None:
    """Write ``card.json`` atomically. Written last: its presence marks a complete expert."""
    atomic_write_text(out_dir / CARD, json.dumps(card, indent=2, sort_keys=False) + "\n")


def read_card(path: Path) -> dict[str, Any]:
    """``path/card.json``, checked: a regular file, JSON nested at most ``utils.MAX_JSON_DEPTH``
    levels, this format and version, and its entries of the right types. Every problem is one
    ``ExpertError``."""
    f = regular_file(path / CARD, "expert card", ExpertError)
    try:
        card = load_json(f.read_bytes())
    except (OSError, ValueError) as e:
        raise ExpertError(f"cannot read expert card {f}: {e}; re-export or retrain the expert") from None
    if not isinstance(card, dict) or card.get("format") != FORMAT or card.get("format_version") != FORMAT_VERSION:
        got = (f"a JSON {type(card).__name__}" if not isinstance(card, dict)
               else f"format={card.get('format')!r:.80}, version={card.get('format_version')!r:.80}")
        raise ExpertError(
            f"{f} is not an {FORMAT} v{FORMAT_VERSION} card ({got}); re-export it with this version of alice-il"
        )
    missing = [k for k in ("env_id", "id", "weights_sha256") if not isinstance(card.get(k), str)]
    missing += [k for k in ("network", "obs_norm") if k not in card]
    if missing:
        raise ExpertError(f"{f} lacks (or has non-string) entries {missing}; re-export or retrain the expert")
    bad = _network_problem(card["network"], card["obs_norm"])
    if bad is not None:
        raise ExpertError(f"{f}: {bad}; re-export or retrain the expert")
    return card


def check_space(card: dict[str, Any], space: Space, where: str) -> None:
    net = card["network"]
    obs_dim, n_out = net["sizes"][0], net["sizes"][-1]
    expected = (space.obs_shape, space.discrete, space.n_actions)
    got = ((obs_dim,), net["head"] == "argmax", n_out)
    if got != expected:
        raise ExpertError(
            f"expert {where} has observation shape {got[0]}, {'discrete' if got[1] else 'continuous'} "
            f"actions of size {got[2]}; env {card['env_id']} has observation shape {space.obs_shape}, "
            f"{'discrete' if space.discrete else 'continuous'} actions of size {space.n_actions}"
        )


def load_exported(path: Path, env_id: str, space: Space) -> Expert:
    """Load an exported expert directory for ``env_id``; verifies env, shapes and the weights hash."""
    card = read_card(path)
    if card["env_id"] != env_id:
        raise ExpertError(
            f"expert {path} was trained for {card['env_id']}, not {env_id}; "
            f"pass an expert for {env_id} (or omit --expert to use the shipped one)"
        )
    weights = regular_file(path / WEIGHTS, "expert weights", ExpertError)  # a FIFO would block the hash
    if not weights.is_file() or file_sha256(weights) != card["weights_sha256"]:
        raise ExpertError(
            f"{weights} is missing or does not match the sha256 in its card; re-export the expert"
        )
    try:
        tensors = load_file(str(weights))
    except Exception as e:  # safetensors raises its own error type on a corrupt header or body
        raise ExpertError(f"cannot read {weights}: {type(e).__name__}: {e}; re-export the expert") from e
    check_network(tensors, card["network"], card["obs_norm"], str(path))
    check_space(card, space, str(path))
    forward = mlp_forward(tensors, card["network"], card["obs_norm"])
    return Expert(env_id, card["id"], card, space, _forward=forward)
