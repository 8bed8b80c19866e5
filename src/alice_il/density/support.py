"""Support coverage: how much of a learner's state sample lies where the expert's sample does.

``coverage(learner, train, heldout)`` standardises by the expert training sample, takes the 99th
percentile of the held-out expert states' nearest-neighbour distance to the training sample as
the support radius, and returns the fraction of learner states within that radius of some
expert training state. Near 1: the demonstrations cover where the learner goes (a bounded
density ratio, the Goldilocks regime); near 0: they do not (Hard). Used by ``alice-il diagnose``
and by ALICE's coverage gate (``min_coverage``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def coverage(learner: np.ndarray, train: np.ndarray, heldout: np.ndarray) -> float:
    """Fraction of ``learner`` rows within the expert support radius of ``train`` (set by ``heldout``)."""
    mu, sd = train.mean(0), train.std(0)
    sd = np.where(sd < 1e-9, 1.0, sd)
    tree = cKDTree((train - mu) / sd)
    thresh = float(np.quantile(tree.query((heldout - mu) / sd)[0], 0.99))
    return float(np.mean(tree.query((learner - mu) / sd)[0] <= thresh))
