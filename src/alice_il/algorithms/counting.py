"""The expert an algorithm that declares ``"expert"`` in its needs gets: every labelled state counted
(part of the algorithm contract, ``alice_il.algorithms.api``, which re-exports it)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from alice_il.envs import Space


class CountingExpert:
    """An expert whose every labelled state is counted: ``label(obs)`` (and ``act``) adds
    ``len(obs)`` to ``queries``; nothing else changes the count.

    The wrapped expert lives only in the closure of the labelling function, not in an attribute:
    ``_expert``, ``expert``, ``__dict__`` and ``vars()`` do not reach it (the class has
    ``__slots__``), and no attribute can be set or deleted after construction (``queries`` cannot
    be reset). This keeps an algorithm honest, not sealed off: code running in the same process can
    still dig the expert out of the closure's cells or through ``gc``, or load an expert itself
    (``alice_il.experts.load_expert``) and label uncounted; the row records the plug-in's source
    digest (``plugins``), so a reviewer can read what it did.
    """

    __slots__ = ("_label", "_count", "space", "id", "history")
    _label: Callable[[np.ndarray], np.ndarray]
    _count: Callable[[], int]
    space: Space
    id: str | None
    history: int

    def __init__(self, expert: Any) -> None:
        count = [0]

        def label(obs: np.ndarray) -> np.ndarray:
            out = expert.label(obs)
            count[0] += len(obs)
            return out

        for name, value in (("_label", label), ("_count", lambda: count[0]), ("space", expert.space),
                            ("id", getattr(expert, "id", None)), ("history", 0)):
            object.__setattr__(self, name, value)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"CountingExpert is read-only: cannot set {name!r}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"CountingExpert is read-only: cannot delete {name!r}")

    @property
    def queries(self) -> int:
        """States labelled so far."""
        return self._count()

    def label(self, obs: np.ndarray) -> np.ndarray:
        return self._label(obs)

    def act(self, obs: np.ndarray, prev_actions: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
        return self.label(obs)
