"""Typed run configuration, parsed strictly: unknown keys are rejected with the nearest valid key,
and every value is range-checked on construction (``RunConfig.check``), before any work."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from alice_il.parse import coerce, from_dict, to_dict, type_hints
from alice_il.types import CHECKPOINTS, STANDARDIZE, ConfigError, check_choice, check_range

__all__ = [
    "LIMITS", "CellFailed", "ConfigError", "RunConfig", "check_choice", "check_preset_key", "check_range", "check_view", "from_dict",
    "json_ready", "to_dict",
]

#: Upper bounds of the run settings: far above any sensible run, low enough that a typo cannot
#: ask for a run that never ends (``alice-il run --demos 1000000000``).
LIMITS = {
    "demos": 100_000, "steps": 100_000_000, "batch_size": 1_000_000, "eval_episodes": 10_000,
    "heldout": 100_000, "max_steps": 1_000_000, "history": 100, "hidden": 16_384, "layers": 32,
}
SEED_LIMIT = 2**31


class CellFailed(Exception):
    """A cell's computation failed after it started (not a refusal of its settings): ``str(e)`` is
    one line naming the cell, its seeds and the cause; ``detail`` is the traceback, if any.
    (Re-exported by ``runner``; here, so the CLI catches it without importing the runner.)"""

    def __init__(self, line: str, detail: str = "") -> None:
        super().__init__(line, detail)
        self.line, self.detail = line, detail

    def __str__(self) -> str:
        return self.line
LEARNER_HEADS = ("auto", "categorical", "deterministic", "gaussian")


@dataclass(frozen=True)
class RunConfig:
    """One cell of an experiment (everything but the seed defines the cell)."""

    env: str = "CartPole-v1"
    """Gymnasium env id (or ``module:EnvName-vN``)."""
    algo: str = "bc"
    """A registered algorithm's name (``alice-il algos`` lists them) or a plug-in's ``module:attr``."""
    seed: int = 0
    demos: int = 25
    """Number of expert demonstration trajectories (per seed)."""
    expert: str | None = None
    """Expert spec: None (shipped zoo expert), a directory, an SB3 .zip, or module:attr."""
    env_kwargs: dict = field(default_factory=dict)
    """Extra keyword arguments for the env constructor."""
    max_steps: int | None = None
    """Horizon T (overrides the env's time limit)."""
    noise: float = 0.0
    """Demonstrator noise: ε-random actions (discrete) or Gaussian σ in half-ranges (continuous)."""
    demo_start_scale: float = 1.0
    """Demonstrations start from a restricted initial-state region: each reset state is pulled
    towards the mean reset state, s ← s̄ + scale·(s − s̄) (1 = the env's own distribution). The
    learner is still evaluated from the full one — an unbounded density ratio by construction."""
    dataset: str | None = None
    """Train on these demonstrations instead of collecting them: an alice-il ``.npz``, ``minari:ID``
    or an imitation-format file (each seed draws ``demos`` of its trajectories)."""
    hide: tuple[int, ...] = ()
    """Observation indices hidden from the learner (the expert sees everything)."""
    history: int = 0
    """Previous actions in the learner's input (bc-h uses max(1, history))."""
    hidden: tuple[int, ...] = (64,)
    """Learner MLP hidden sizes; () is linear."""
    head: str = "auto"
    lr: float = 1e-3
    steps: int = 100_000
    """Optimisation steps per fit (the paper: 100k)."""
    batch_size: int = 256
    weight_decay: float = 0.0
    val_fraction: float | None = None
    """Fraction of each seed's demonstration trajectories held out for validation (best-val
    checkpoints, held-out selection). None: the algorithm's default (its registration's
    ``val_fraction``): 0, train on all, unless it selects by a held-out loss on demonstrations,
    as ALICE-Cov does (rows record the value used as ``val_fraction``)."""
    standardize: str = "feature"
    """Learner input scaling: feature | global | none (``FitConfig.standardize``)."""
    checkpoint: str = "best-val"
    """Weights a fit returns: best-val | final (``FitConfig.checkpoint``)."""
    eval_episodes: int = 50
    heldout: int = 10
    """Extra expert trajectories (never trained on) for the held-out error."""
    params: dict = field(default_factory=dict)
    """Algorithm-specific settings (validated by the algorithm's own config)."""
    preset: str | None = None
    """Name of the difficulty preset this cell came from, if any (recorded only)."""

    def __post_init__(self) -> None:
        hints = type_hints(type(self))
        for f in fields(self):  # coerce (lists -> tuples, 2.0 -> 2) and type-check every field
            object.__setattr__(self, f.name, coerce(f.name, hints[f.name], getattr(self, f.name)))
        self.check()

    def check(self) -> None:
        """Raise ``ConfigError`` (field, bad value, valid range) on any out-of-range setting.

        Checks that need the env (hide indices within its observation, env_kwargs it accepts, a
        time limit) or the expert are in ``alice_il.experiments.validate.check_cell``.
        """
        if not self.env:
            raise ConfigError("env must name a Gymnasium env id, got ''")
        check_range("seed", self.seed, 0, SEED_LIMIT, integer=True, hi_open=True)
        check_range("demos", self.demos, 1, LIMITS["demos"], integer=True)
        check_range("noise", self.noise, 0, 1, fix="ε (discrete) or σ in half-ranges (continuous)")
        check_range("demo_start_scale", self.demo_start_scale, 0, 1, fix="1 = the env's own initial states")
        if self.max_steps is not None:
            check_range("max_steps", self.max_steps, 1, LIMITS["max_steps"], integer=True)
        if "max_episode_steps" in self.env_kwargs:
            raise ConfigError("env_kwargs.max_episode_steps is not an env keyword; set max_steps (--max-steps) instead")
        if any(not isinstance(k, str) for k in self.env_kwargs):
            raise ConfigError(f"env_kwargs keys must be strings, got {sorted(map(repr, self.env_kwargs))}")
        check_view(self.hide, self.hidden, self.history)
        check_choice("head", self.head, LEARNER_HEADS)
        check_range("lr", self.lr, 0, None, lo_open=True)
        check_range("steps", self.steps, 1, LIMITS["steps"], integer=True)
        check_range("batch_size", self.batch_size, 1, LIMITS["batch_size"], integer=True)
        check_range("weight_decay", self.weight_decay, 0, None)
        if self.val_fraction is not None:
            check_range("val_fraction", self.val_fraction, 0, 1, hi_open=True)
        check_choice("standardize", self.standardize, STANDARDIZE)
        check_choice("checkpoint", self.checkpoint, CHECKPOINTS)
        check_range("eval_episodes", self.eval_episodes, 1, LIMITS["eval_episodes"], integer=True)
        check_range("heldout", self.heldout, 0, LIMITS["heldout"], integer=True)

    def cell(self) -> dict[str, Any]:
        d = to_dict(self)
        d.pop("seed")
        return d

    @property
    def effective_history(self) -> int:
        return max(1, self.history) if self.algo == "bc-h" else self.history


def env_kwargs_of(cfg: RunConfig) -> dict[str, Any]:
    """The keyword arguments ``cfg``'s env is made with: its ``env_kwargs``, and ``max_steps`` as
    ``max_episode_steps``."""
    kw = dict(cfg.env_kwargs)
    if cfg.max_steps is not None:
        kw["max_episode_steps"] = cfg.max_steps
    return kw


def check_view(hide: Any, hidden: Any, history: Any) -> None:
    """Ranges of the learner's view and class (``RunConfig`` and ``alice-il diagnose``); that the
    hide indices fall within the env's observation is ``validate.check_learner``'s part."""
    for i in hide:
        check_range("hide index", i, 0, None, integer=True, fix="indices count from 0")
    if len(set(hide)) != len(hide):
        raise ConfigError(f"hide lists an index twice: {list(hide)}")
    check_range("history", history, 0, LIMITS["history"], integer=True)
    if len(hidden) > LIMITS["layers"]:
        raise ConfigError(f"hidden has {len(hidden)} layers; at most {LIMITS['layers']}")
    for h in hidden:
        check_range("hidden size", h, 1, LIMITS["hidden"], integer=True, fix="() (--hidden '') is a linear policy")


def check_preset_key(d: dict[str, Any], where: str) -> dict[str, Any]:
    """``d`` unchanged if its ``preset`` is unset or a name (a string); before ``apply_preset``."""
    if d.get("preset") is not None and not isinstance(d["preset"], str):
        raise ConfigError(f"{where}.preset must be a preset name (a string), got {d['preset']!r}")
    return d


def json_ready(x: Any) -> Any:
    """``x`` with NaN/inf as None and NumPy scalars/arrays as Python values: strict JSON
    (``json.dumps(..., allow_nan=False)``) for results rows and ``--json`` output."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple | np.ndarray):
        return [json_ready(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
