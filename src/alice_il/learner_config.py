"""The learner's settings: its class and view (``PolicyConfig``, ``features``) and its
optimisation (``FitConfig``), re-exported by ``alice_il.policies`` and ``alice_il.algorithms.fit``.

They live here, apart from the models and the fit, because those import torch: the command line
checks a run's learner view and an algorithm's params (whose configs hold these) before torch is
imported, so a bad ``--hide`` or ``--param`` is refused in a second.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from alice_il.envs import Space
from alice_il.envs.wrappers import encode_actions
from alice_il.types import CHECKPOINTS, STANDARDIZE, check_choice

#: The action heads (``alice_il.policies.heads``).
HEADS = ("categorical", "deterministic", "gaussian")
#: The hidden layers' activations (``alice_il.policies.ACTIVATIONS`` holds their functions).
ACTIVATION_NAMES = ("relu", "tanh")


@dataclass(frozen=True)
class PolicyConfig:
    """The learner class. ``hidden=()`` is a linear policy."""

    hidden: tuple[int, ...] = (64,)
    activation: str = "relu"
    head: str = "auto"  # auto: categorical for discrete, deterministic for continuous
    history: int = 0
    hide: tuple[int, ...] = ()

    def resolved(self, space: Space) -> PolicyConfig:
        head = self.head
        if head == "auto":
            head = "categorical" if space.discrete else "deterministic"
        if head not in HEADS:
            raise ValueError(f"unknown head {head!r}; choose one of {HEADS}")
        if (head == "categorical") != space.discrete:
            raise ValueError(f"head {head!r} does not fit a {'discrete' if space.discrete else 'continuous'} action space")
        if self.activation not in ACTIVATION_NAMES:
            raise ValueError(f"unknown activation {self.activation!r}; choose one of {sorted(ACTIVATION_NAMES)}")
        bad = [i for i in self.hide if not 0 <= i < space.obs_shape[0]]
        if bad:
            raise ValueError(f"hide indices {bad} out of range for observations of size {space.obs_shape[0]}")
        return replace(self, head=head, hidden=tuple(self.hidden), hide=tuple(sorted(set(self.hide))))


def keep_indices(cfg: PolicyConfig, space: Space) -> np.ndarray:
    hide = set(cfg.hide)
    return np.array([i for i in range(space.obs_shape[0]) if i not in hide], dtype=np.int64)


def features(obs: np.ndarray, prev_actions: np.ndarray, cfg: PolicyConfig, space: Space) -> np.ndarray:
    """The learner's input: masked observation + encoded previous actions, (n, F) float32."""
    obs = np.asarray(obs, dtype=np.float32)
    x = obs[:, keep_indices(cfg, space)]
    if cfg.history == 0:
        return x
    prev = np.asarray(prev_actions)[:, : cfg.history]
    return np.concatenate([x, encode_actions(prev, space.discrete, space.n_actions)], axis=1)


@dataclass(frozen=True)
class FitConfig:
    """Optimisation settings."""

    lr: float = 1e-3
    """Adam learning rate."""
    steps: int = 100_000
    """Gradient steps (the paper's classic-control budget is 100k)."""
    batch_size: int = 256
    """Minibatch size per member."""
    weight_decay: float = 0.0
    """L2 penalty (decoupled, AdamW)."""
    eval_every: int = 1_000
    """Validate (and checkpoint the best member) every this many steps."""
    standardize: str = "feature"
    """Input scaling, from the member's own training rows (so rows stay batch-independent):
    ``"feature"`` (each feature to mean 0, std 1), ``"global"`` (each feature centred, all divided
    by one scale, the RMS of the features' stds: the observation's relative scales are kept) or
    ``"none"`` (the raw features; the policy records mean 0, std 1)."""
    checkpoint: str = "best-val"
    """Weights each member returns: ``"best-val"`` (lowest validation loss, checked every
    ``eval_every`` steps; a warm start is a candidate too) or ``"final"`` (the last step's;
    validation is still computed and logged). Without validation rows both are the final weights."""

    def __post_init__(self) -> None:
        check_choice("standardize", self.standardize, STANDARDIZE)
        check_choice("checkpoint", self.checkpoint, CHECKPOINTS)
