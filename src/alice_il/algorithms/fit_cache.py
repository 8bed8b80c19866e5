"""A content-addressed cache of fitted members: a fit is never computed twice.

Cells of a suite share work: the held-out BC start of ``alice-cov``, its forward variant, ``alice``
and the FAIL algorithms is one fit of one seed's demonstrations, and ``alice``'s refit on all of a
gated seed's demonstrations is the ``bc`` cell's fit. Every supervised fit goes through
``fit.fit_policies``, and each of its members is bit-identical whatever batch it trains in (batch
independence), so a member's result is a function of what it is given. Its **key** hashes all of
that: its training and validation rows in order (features, labels and weights), its seed, the
resolved ``PolicyConfig``, the ``Space``, the ``FitConfig``, the loss's ``key`` (a loss without one
is not cached), the warm start's weights and normaliser, torch's thread count, and the cache's
``context`` (its creator's digest of the code and the platform, ``experiments.provenance.fit_cache``),
so an entry never crosses code versions or machine types. Its **value** is one ``.npz`` file
(``allow_pickle=False``; the history and info as JSON text inside it), written atomically; an
entry that cannot be read is a miss, trained again and rewritten.

No cache is active unless one is installed with ``using(cache)``: the runner installs one for
every cell (``alice-il run`` and ``bench``; ``$ALICE_IL_FIT_CACHE=0`` turns it off), the Python
APIs only when asked.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from alice_il.algorithms.api import Trained, TrainResult
from alice_il.envs import Space
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig
from alice_il.types import ConfigError
from alice_il.utils import atomic_path

#: Counters of this process: members served from a cache and members trained under one.
STATS = {"hits": 0, "trained": 0}
_FORMAT = "alice-il-fit/1"


@dataclass
class Entry:
    """One member of a fit, as the cache stores it."""

    state: dict[str, np.ndarray]  # the model's layers, "w0", "b0", ... (``EnsembleMLP.member_state``)
    mean: np.ndarray
    std: np.ndarray
    best_val: float
    best_step: int
    history: list[dict[str, Any]] = field(default_factory=list)  # its history rows, without "member"
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def of(cls, member: Any, history: list[dict[str, Any]]) -> Entry:
        """The entry of a fit's ``Trained`` member (its policy a ``LearnerPolicy``)."""
        policy = member.policy
        state = {k: v.numpy() for k, v in policy.model.member_state(0).items()}
        return cls(state, np.asarray(policy.mean), np.asarray(policy.std), float(member.info["best_val"]),
                   int(member.info["best_step"]), [{k: v for k, v in r.items() if k != "member"} for r in history],
                   dict(policy.info))

    def policy(self, pcfg: PolicyConfig, space: Space, sizes: list[int]) -> LearnerPolicy:
        model = EnsembleMLP.from_members([{k: torch.from_numpy(v) for k, v in self.state.items()}], sizes, pcfg.activation)
        return LearnerPolicy(pcfg, space, self.mean.copy(), self.std.copy(), model, dict(self.info))


@dataclass
class FitCache:
    """Entries under ``root``, for the code and platform that ``context`` names."""

    root: Path
    context: str

    def keys(self, X: np.ndarray, Y: np.ndarray, train_idx: Sequence[np.ndarray], val_idx: Sequence[np.ndarray],
             seeds: Sequence[int], pcfg: PolicyConfig, space: Space, fcfg: Any, weights: np.ndarray | None,
             init: list[LearnerPolicy] | None, loss: Any) -> list[str] | None:
        """Each member's key (``pcfg`` resolved), or None when the loss has no ``key``."""
        loss_key = "default" if loss is None else getattr(loss, "key", None)
        if not isinstance(loss_key, str):
            return None
        common = _Hash()
        common.text(_FORMAT, self.context, str(torch.get_num_threads()), loss_key)
        common.json(asdict(pcfg), asdict(fcfg))
        common.space(space)
        W = None if weights is None else np.broadcast_to(np.asarray(weights, dtype=np.float32), (len(seeds), len(X)))
        out = []
        for m, (tr, va) in enumerate(zip(train_idx, val_idx)):
            h = common.copy()
            h.text(str(int(seeds[m])))
            h.arrays(X[tr], Y[tr], X[va], Y[va])
            h.arrays(*(() if W is None else (W[m, tr], W[m, va])))
            if init is None:
                h.text("cold")
            else:
                p = init[m]
                h.arrays(*(t.numpy() for t in p.model.member_state(0).values()), np.asarray(p.mean), np.asarray(p.std))
            out.append(h.hexdigest())
        return out

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def get(self, key: str, sizes: list[int]) -> Entry | None:
        """The entry, or None if it is absent, unreadable or not of ``sizes``."""
        try:
            with np.load(self.path(key), allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                state = {f"{p}{i}": z[f"{p}{i}"] for i in range(len(sizes) - 1) for p in "wb"}
                member = Entry(state, z["mean"], z["std"], float(z["best_val"]), int(z["best_step"]),
                                meta["history"], meta["info"])
        except Exception:  # noqa: BLE001 — absent, torn, foreign or damaged: a miss, trained again
            return None
        want = {f"w{i}": (1, o, n) for i, (n, o) in enumerate(zip(sizes[:-1], sizes[1:]))}
        want |= {f"b{i}": (1, o, 1) for i, o in enumerate(sizes[1:])}
        ok = meta.get("format") == _FORMAT and all(state[k].shape == s for k, s in want.items())
        ok = ok and member.mean.shape == member.std.shape == (sizes[0],) and isinstance(member.info, dict)
        return member if ok and all(isinstance(r, dict) and "step" in r for r in member.history) else None

    def put(self, key: str, member: Entry) -> None:
        """Write the entry atomically; a full or read-only folder only costs the next fit its training."""
        meta = json.dumps({"format": _FORMAT, "history": member.history, "info": member.info})
        with contextlib.suppress(OSError, ConfigError), atomic_path(self.path(key)) as tmp, open(tmp, "wb") as f:
            arrays = {"meta": np.array(meta), "mean": member.mean, "std": member.std,
                      "best_val": np.float64(member.best_val), "best_step": np.int64(member.best_step), **member.state}
            np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy's stub types every keyword as its allow_pickle


class _Hash:
    """SHA-256 over tagged, length-prefixed parts (so no two sequences of parts collide)."""

    def __init__(self, h: Any = None) -> None:
        self.h = hashlib.sha256() if h is None else h

    def copy(self) -> _Hash:
        return _Hash(self.h.copy())

    def _part(self, tag: bytes, data: bytes) -> None:
        self.h.update(tag + len(data).to_bytes(8, "little") + data)

    def text(self, *parts: str) -> None:
        for p in parts:
            self._part(b"t", p.encode())

    def json(self, *objs: Any) -> None:
        for o in objs:
            self._part(b"j", json.dumps(o, sort_keys=True).encode())

    def arrays(self, *arrays: np.ndarray) -> None:
        for a in arrays:
            a = np.ascontiguousarray(a)
            self._part(b"a", f"{a.dtype.str}{a.shape}".encode())
            self._part(b"d", a.tobytes())

    def space(self, space: Space) -> None:
        self.json([list(space.obs_shape), bool(space.discrete), int(space.n_actions)])
        for bound in (space.low, space.high):
            if bound is None:
                self.text("unbounded")
            else:
                self.arrays(np.asarray(bound))

    def hexdigest(self) -> str:
        return self.h.hexdigest()[:32]


_ACTIVE: list[FitCache | None] = [None]


def active() -> FitCache | None:
    """The cache ``fit_policies`` uses now (None: every member is trained)."""
    return _ACTIVE[-1]


@contextlib.contextmanager
def using(cache: FitCache | None) -> Iterator[FitCache | None]:
    """Fits inside the block use ``cache`` (None: no cache)."""
    _ACTIVE.append(cache)
    try:
        yield cache
    finally:
        _ACTIVE.pop()


def load(cache: FitCache, keys: list[str], sizes: list[int]) -> tuple[list[Entry | None], list[int]]:
    """Each member's entry (None for a miss) and the members to train: the first of each missing key."""
    got = [cache.get(k, sizes) for k in keys]
    first: dict[str, int] = {}
    for m, g in enumerate(got):
        if g is None:
            first.setdefault(keys[m], m)
    STATS["hits"] += len(keys) - len(first)
    STATS["trained"] += len(first)
    return got, sorted(first.values())


def assemble(members: list[Entry], pcfg: PolicyConfig, space: Space,
             sizes: list[int]) -> TrainResult:
    """The fit's result from its members' entries: each member's policy with its best validation loss
    and step, and the history (chunk-major, then member, as a fit logs it)."""
    n = {len(m.history) for m in members}
    if len(n) != 1:
        raise ValueError(f"the members of one fit logged {sorted(n)} history rows; a fit logs the same number for each")
    history = [{"step": m.history[c]["step"], "member": s, **m.history[c]}  # the fit's column order
               for c in range(n.pop()) for s, m in enumerate(members)]
    return TrainResult([Trained(m.policy(pcfg, space, sizes), {"best_val": m.best_val, "best_step": m.best_step})
                        for m in members], history)
