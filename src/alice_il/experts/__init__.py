"""Experts: labelling oracles and policies for the benchmark envs.

* ``load_expert(spec, env_id)``: the shipped expert (``None`` / ``"zoo"``), an exported
  directory, an SB3 ``.zip``, or a scripted ``module:attr`` callable.
* ``train_expert(env_id)``: train with SB3 (or SBX) from ``RECIPES[env_id]``, export to
  safetensors + JSON card, cache under the data folder (``alice_il.experts.training``, imported
  on the first call).
* ``export_zip(model_zip, env_id, out_dir, trust_pickle=True)``: an SB3 model to that format,
  acting bit-identically to its ``predict`` (``alice-il expert export``).
* Shipped experts live in ``alice_il/experts/zoo/<env_id>/`` and load without SB3.

See docs/guides/experts.md for the format, the recipes and the measured returns.

The names are imported on first use (``from alice_il.experts import load_expert`` imports its
module then), so ``alice_il.experts.digest`` and a refusal's ``ExpertError`` import no torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from alice_il.types import ExpertError

if TYPE_CHECKING:
    from alice_il.experts.core import Expert, evaluate
    from alice_il.experts.load import load_expert, shipped_experts
    from alice_il.experts.recipes import PAPER_DQN, RECIPES
    from alice_il.experts.train import export_zip, train_expert

#: Where each lazily imported name lives (``alice_il.experts.<module>``).
_LAZY = {"Expert": "core", "evaluate": "core", "load_expert": "load", "shipped_experts": "load",
         "PAPER_DQN": "recipes", "RECIPES": "recipes", "export_zip": "train", "train_expert": "train"}

__all__ = [
    "PAPER_DQN",
    "RECIPES",
    "Expert",
    "ExpertError",
    "evaluate",
    "export_zip",
    "load_expert",
    "shipped_experts",
    "train_expert",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value
