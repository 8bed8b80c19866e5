"""``train_expert``, the entry point of expert training (``alice_il.experts.training``), which it
imports on its first call."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def train_expert(env_id: str, **options: Any) -> Path:
    """Train (or fetch from the cache) the expert for ``env_id`` and return its exported
    directory: ``alice_il.experts.training.train.train_expert``, whose docstring lists the
    options (``seed``, ``recipe``, ``out_dir``, ``eval_episodes``, ``max_leg_s``, ...)."""
    from alice_il.experts.training.train import train_expert as train

    return train(env_id, **options)
