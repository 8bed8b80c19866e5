"""Named seed streams: every random choice of a run derives from (run seed, stream name, indices).

One place for every seed, so no two uses can meet (ad-hoc offsets do: demonstration seeds
``1,000,000·(s+1)`` and an evaluation base ``2,000,000,000 + 100,000·s`` collide at s = 1999).
A stream is a NumPy ``SeedSequence`` over ``[seed, stream id, *indices]``; different names,
seeds or indices give statistically independent streams, and the same ones give the same
numbers on any machine.

* ``reset_seed(seed, name, *idx)``: a base reset seed for a roll-out (episode i of a roll-out
  resets with ``base + i``; the bases are 31-bit, so episodes of different streams do not meet
  in practice);
* ``rng(seed, name, *idx)``: a ``numpy.random.Generator``;
* ``torch_seed(seed, name, *idx)``: an integer for ``torch.Generator().manual_seed``.

``STREAMS`` lists every name in use; asking for another one is an error (a typo would otherwise
silently share a stream).
"""

from __future__ import annotations

import numpy as np

#: Every named stream, with a fixed id (never renumber: ids are part of the numbers).
STREAMS: dict[str, int] = {
    "demos": 1,  # the cached demonstrations of a run seed
    "heldout": 2,  # held-out expert trajectories (never trained on)
    "eval": 3,  # evaluation episodes of the learner
    "reference": 4,  # evaluation episodes of the expert and random reference returns
    "random-policy": 5,  # the random baseline's actions
    "init": 10,  # learner initialisation
    "minibatch": 11,  # minibatch draws of a supervised fit
    "val-split": 12,  # which trajectories are held out for validation
    "dagger-rollout": 20,  # DAgger's β-mixture roll-outs, per round
    "dagger-mixture": 21,  # DAgger's per-step β coins
    "dagger-split": 22,  # validation split of a DAgger round's new trajectories
    "cov-rollout": 30,  # ALICE-Cov iterative roll-outs, per iteration
    "cov-ratio": 31,  # density-ratio fits, per iteration
    "forward-rollin": 32,  # forward-training roll-ins
    "cov-score-rollout": 33,  # alice: roll-outs that score the forward candidate
    "cov-score-ratio": 34,  # alice: the forward candidate's density-ratio fit
    "fail-rollout": 40,  # FAIL / Cov-FAIL iterative roll-outs, per iteration
    "fail-minibatch": 41,  # FAIL minibatches and sampled actions
    "fail-features": 42,  # the adversary's random Fourier features
    "fail-rollin": 43,  # FAIL forward roll-ins
    "fail-bootstrap": 44,  # resamples of an iterate's roll-out episodes (guarded selection)
    "diagnose": 50,  # diagnose's roll-outs
    "plugin": 90,  # free for plug-in algorithms: rng(seed, "plugin", any ints)
    "dart-rollout": 91,  # DART's noisy demonstrations
    "gail": 92,  # GAIL's policy optimisation
    "airl": 95,  # AIRL's policy optimisation
    "reset-irl": 96,  # reset-based IRL's policy optimisation and its expert-state resets
    "iq-learn": 97,  # IQ-Learn's initialisation, minibatches, action samples and env resets
    "sqil": 93,  # SQIL's off-policy learner (SB3 seed: torch, NumPy, env resets)
}

_RESET_BITS = 31


def _sequence(seed: int, name: str, idx: tuple[int, ...]) -> np.random.SeedSequence:
    if name not in STREAMS:
        raise KeyError(f"unknown seed stream {name!r}; known: {', '.join(sorted(STREAMS))}")
    return np.random.SeedSequence([int(seed), STREAMS[name], *(int(i) for i in idx)])


def rng(seed: int, name: str, *idx: int) -> np.random.Generator:
    """A NumPy generator for stream ``name`` of run seed ``seed`` (and optional indices)."""
    return np.random.Generator(np.random.PCG64(_sequence(seed, name, idx)))


def reset_seed(seed: int, name: str, *idx: int) -> int:
    """A base env reset seed (31-bit) for stream ``name``: episode i resets with base + i."""
    return int(_sequence(seed, name, idx).generate_state(1, dtype=np.uint32)[0] >> (32 - _RESET_BITS))


def torch_seed(seed: int, name: str, *idx: int) -> int:
    """A 63-bit integer seed for a ``torch.Generator``."""
    return int(_sequence(seed, name, idx).generate_state(1, dtype=np.uint64)[0] >> 1)
