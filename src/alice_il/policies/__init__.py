"""Learner policies: MLP / linear models over a learner-side view of the observation.

The view: observation indices in ``hide`` are dropped (partial observability) and the last
``history`` executed actions are appended (one-hot for discrete; BC+H is history = 1).
Heads: ``categorical`` (discrete, cross-entropy), ``deterministic`` (continuous, MSE on the
tanh-squashed action, which respects the bounds) and ``gaussian`` (continuous, NLL; acts with
its mean) — decoding, log-density, sampling and the squash live in ``policies.heads``. Models are
*ensembles*: S members with stacked parameters evaluated by batched matmuls, so S seeds train as
one model (``alice_il.algorithms.fit``); every forward pass (batched, one member, per-row time
steps, NumPy) is the one layer loop ``mlp`` with its own affine op. A ``LearnerPolicy`` is one
member plus its observation normalisation; weights are saved as safetensors + JSON.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from alice_il.envs import Space
from alice_il.learner_config import PolicyConfig as PolicyConfig
from alice_il.learner_config import features as features
from alice_il.learner_config import keep_indices as keep_indices
from alice_il.policies.heads import decode as decode  # re-exported: alice_il.policies.decode
from alice_il.policies.heads import imitation_loss as imitation_loss
from alice_il.policies.heads import squash
from alice_il.utils import atomic_path, atomic_write_text

# PolicyConfig, features and keep_indices live in alice_il.learner_config (no torch), re-exported here
ACTIVATIONS = {"relu": torch.relu, "tanh": torch.tanh}
NP_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {"relu": lambda h: np.maximum(h, 0.0), "tanh": np.tanh}
FORMAT_VERSION = 1


def feature_dim(cfg: PolicyConfig, space: Space) -> int:
    return len(keep_indices(cfg, space)) + cfg.history * space.n_actions


def out_dim(cfg: PolicyConfig, space: Space) -> int:
    return space.n_actions * (2 if cfg.head == "gaussian" else 1)


#: Each member's block of a parameter is padded to a multiple of this many elements, so element-
#: wise kernels (the fused AdamW update) run every element through their vectorised path; a
#: member's numbers then do not depend on how many members share the tensor (batch-independent
#: rows: ``tests/test_batch_independence.py``).
MEMBER_ALIGN = 64


def _padded(n: int) -> int:
    return -(-n // MEMBER_ALIGN) * MEMBER_ALIGN


class EnsembleMLP(torch.nn.Module):
    """S independent MLPs with stacked parameters: (S, B, in) -> (S, B, out).

    Layer i's weights are ``weights[i]``: (S, out, in) and biases ``biases[i]``: (S, out, 1),
    views into padded per-member storage (``MEMBER_ALIGN``), applied in a feature-major layout,
    (S, out, in) @ (S, in, B): on CPU this is 1.3-2x faster than (S, B, in) @ (S, in, out) for the
    thin matrices of imitation policies (benchmarks/).
    """

    def __init__(self, sizes: list[int], n_members: int, activation: str = "relu", seeds: list[int] | None = None):
        super().__init__()
        self.sizes, self.activation = list(sizes), activation
        seeds = list(range(n_members)) if seeds is None else list(seeds)
        self._w = torch.nn.ParameterList()
        self._b = torch.nn.ParameterList()
        ws: list[list[torch.Tensor]] = [[] for _ in sizes[1:]]
        bs: list[list[torch.Tensor]] = [[] for _ in sizes[1:]]
        for seed in seeds:  # each member is initialised exactly as a lone model with that seed
            g = torch.Generator().manual_seed(int(seed))
            for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
                bound = 1.0 / math.sqrt(a)  # torch.nn.Linear's default init
                ws[i].append((torch.rand(b, a, generator=g) * 2 - 1) * bound)
                bs[i].append((torch.rand(b, 1, generator=g) * 2 - 1) * bound)
        for wl, bl in zip(ws, bs):
            self._w.append(torch.nn.Parameter(_pack(torch.stack(wl))))
            self._b.append(torch.nn.Parameter(_pack(torch.stack(bl))))

    @property
    def n_members(self) -> int:
        return int(self._w[0].shape[0])

    @property
    def weights(self) -> list[torch.Tensor]:
        """Per layer (S, out, in): views of the padded parameters (writes go through)."""
        return [p[:, : o * i].view(-1, o, i) for p, i, o in zip(self._w, self.sizes[:-1], self.sizes[1:])]

    @property
    def biases(self) -> list[torch.Tensor]:
        """Per layer (S, out, 1): views of the padded parameters."""
        return [p[:, :o].view(-1, o, 1) for p, o in zip(self._b, self.sizes[1:])]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_t(x.transpose(1, 2)).transpose(1, 2)

    def forward_t(self, h: torch.Tensor) -> torch.Tensor:
        """Feature-major forward: (S, in, B) -> (S, out, B)."""
        return mlp(h, list(zip(self.weights, self.biases)), _batched_layer, ACTIVATIONS[self.activation])

    def member_forward(self, s: int, x: torch.Tensor) -> torch.Tensor:
        """Member ``s`` alone on rows ``x`` (n, in) -> (n, out): the same numbers whatever the
        other members' rows (a batched forward over rows padded to the longest member would not be)."""
        layers = [(w[s], b[s, :, 0]) for w, b in zip(self.weights, self.biases)]
        return mlp(x, layers, lambda h, w, b: torch.addmm(b, h, w.T), ACTIVATIONS[self.activation])

    def member_state(self, s: int) -> dict[str, torch.Tensor]:
        out = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            out[f"w{i}"] = w.detach()[s : s + 1].clone()
            out[f"b{i}"] = b.detach()[s : s + 1].clone()
        return out

    @classmethod
    def from_members(cls, states: list[dict[str, torch.Tensor]], sizes: list[int], activation: str) -> EnsembleMLP:
        m = cls(sizes, len(states), activation)
        with torch.no_grad():
            for i, (w, b) in enumerate(zip(m.weights, m.biases)):
                w.copy_(torch.cat([st[f"w{i}"] for st in states]))
                b.copy_(torch.cat([st[f"b{i}"] for st in states]))
        return m


Layer = Callable[[Any, Any, Any], Any]


def mlp(h: Any, layers: Sequence[tuple[Any, Any]], affine: Layer, act: Callable[[Any], Any]) -> Any:
    """The MLP forward pass every learner shares: ``h = affine(h, w, b)`` per (weight, bias) layer
    with ``act`` between layers (not after the last). The caller picks the affine op for its layout
    (batched feature-major ``baddbmm``, one member's ``addmm``, gathered per-row weights, NumPy)."""
    n = len(layers)
    for i, (w, b) in enumerate(layers):
        h = affine(h, w, b)
        if i < n - 1:
            h = act(h)
    return h


def bmm(a: torch.Tensor, b: torch.Tensor, add: torch.Tensor | None = None) -> torch.Tensor:
    """``add + a @ b`` over a leading batch (members, or members' rows), whose item i does not
    depend on the batch size: for a batch of one, ``bmm`` and its backward take other kernels than
    for two or more (on shapes with a size-1 dimension: one input feature, one row, one bucket),
    with another summation and FMA order. A batch of one runs beside a detached copy of itself,
    and both operands get row-major strides first (the stride of a size-1 dimension, as a transpose
    leaves it, also selects the kernel)."""
    a, b = _canonical_strides(a), _canonical_strides(b)
    if a.shape[0] == 1:
        two = [torch.cat([x, x.detach()]) for x in (a, b)]
        return bmm(two[0], two[1], None if add is None else torch.cat([add, add.detach()]))[:1]
    return torch.bmm(a, b) if add is None else torch.baddbmm(add, a, b)


def _batched_layer(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(S, out, in) @ (S, in, B) + (S, out, 1), with the gradient re-strided (``_canonical_strides``).
    A lone member takes the batch-size-independent ``bmm`` where its product has a size-1 dimension
    (the only shapes on which a batch of one differs; ``tests/test_batch_independence.py``). The
    input gets row-major strides (``forward`` passes a transposed view), so every path sees one layout."""
    h = _canonical_strides(h)
    if w.shape[0] == 1 and 1 in (w.shape[1], w.shape[2], h.shape[2]):
        h = bmm(w, h, b)
    else:
        h = torch.baddbmm(b, w, h)
    if h.requires_grad:
        h.register_hook(_canonical_strides)
    return h


def _canonical_strides(g: torch.Tensor) -> torch.Tensor:
    """The same gradient with row-major strides. A size-1 dimension (a 1-d action, a batch of one)
    can arrive with any stride, and ``bmm`` then takes a batch-size-dependent path for S ≥ 2:
    canonical strides keep each member's backward the same whatever the number of members."""
    if not g.is_contiguous():
        g = g.contiguous()
    strides, acc = [], 1
    for size in reversed(g.shape):
        strides.append(acc)
        acc *= size
    canon = tuple(reversed(strides))
    return g if g.stride() == canon else g.as_strided(g.shape, canon)


def _pack(x: torch.Tensor) -> torch.Tensor:
    """(S, ...) -> (S, padded) with each member's values first and zeros after."""
    flat = x.reshape(len(x), -1)
    out = torch.zeros(len(x), _padded(flat.shape[1]), dtype=x.dtype)
    out[:, : flat.shape[1]] = flat
    return out


@dataclass
class LearnerPolicy:
    """One trained learner: config, normalisation and an S=1 ensemble model. Implements ``Policy``."""

    cfg: PolicyConfig
    space: Space
    mean: np.ndarray
    std: np.ndarray
    model: EnsembleMLP
    info: dict = field(default_factory=dict)
    _np: tuple[tuple[int, ...], list[tuple[np.ndarray, np.ndarray]]] = field(
        default=((), []), init=False, repr=False, compare=False)

    @property
    def history(self) -> int:
        return self.cfg.history

    def _np_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """NumPy views of the weights, (out, in) and (out,) per layer. Views share the parameters'
        memory, so in-place training shows through; they are rebuilt when a parameter's storage
        moves (building them costs more than a roll-out step's forward pass)."""
        key = tuple(q.data_ptr() for q in self.model.parameters())
        if key != self._np[0]:
            layers = [(w.detach().numpy()[0], b.detach().numpy()[0, :, 0]) for w, b in zip(self.model.weights, self.model.biases)]
            self._np = (key, layers)
        return self._np[1]

    def outputs(self, obs: np.ndarray, prev_actions: np.ndarray) -> torch.Tensor:
        x = (features(obs, prev_actions, self.cfg, self.space) - self.mean) / self.std
        with torch.no_grad():
            return self.model(torch.from_numpy(x.astype(np.float32))[None])[0]

    def act(self, obs: np.ndarray, prev_actions: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """Greedy actions for a batch. Runs in NumPy on views of the weights: for the small
        batches of a roll-out this is several times faster than dispatching torch ops."""
        h = (features(obs, prev_actions, self.cfg, self.space) - self.mean) / self.std
        h = mlp(h, self._np_layers(), lambda x, w, b: x @ w.T + b, NP_ACTIVATIONS[self.cfg.activation])
        if self.cfg.head == "categorical":
            return h.argmax(-1).astype(np.int64)
        low, high = self.space.low, self.space.high
        assert low is not None and high is not None
        return squash(h[:, : self.space.n_actions], low, high).astype(np.float32)

    def probs(self, obs: np.ndarray, prev_actions: np.ndarray) -> np.ndarray:
        assert self.cfg.head == "categorical"
        return torch.softmax(self.outputs(obs, prev_actions), -1).numpy()


def _space_json(space: Space) -> dict:
    return {
        "obs_shape": list(space.obs_shape),
        "discrete": space.discrete,
        "n_actions": space.n_actions,
        "low": None if space.low is None else space.low.tolist(),
        "high": None if space.high is None else space.high.tolist(),
    }


def _space_from_json(d: dict) -> Space:
    arr = lambda v: None if v is None else np.asarray(v, dtype=np.float32)  # noqa: E731
    return Space(tuple(d["obs_shape"]), bool(d["discrete"]), int(d["n_actions"]), arr(d["low"]), arr(d["high"]))


def save_policy(policy: LearnerPolicy, directory: str | Path) -> Path:
    """Write ``policy.safetensors`` and ``policy.json`` into ``directory`` (atomically, each)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    tensors = dict(policy.model.member_state(0))
    tensors["obs_mean"] = torch.from_numpy(np.asarray(policy.mean, dtype=np.float32))
    tensors["obs_std"] = torch.from_numpy(np.asarray(policy.std, dtype=np.float32))
    with atomic_path(d / "policy.safetensors") as tmp:
        save_file(tensors, str(tmp))
    meta = {
        "format": "alice-il-policy",
        "version": FORMAT_VERSION,
        "kind": "stationary",
        "config": asdict(policy.cfg),
        "space": _space_json(policy.space),
        "sizes": policy.model.sizes,
        "info": policy.info,
    }
    atomic_write_text(d / "policy.json", json.dumps(meta, indent=2))
    return d


def load_policy(directory: str | Path) -> LearnerPolicy:
    d = Path(directory)
    try:
        meta = json.loads((d / "policy.json").read_text())
        tensors = load_file(str(d / "policy.safetensors"))
    except (OSError, json.JSONDecodeError, Exception) as e:  # safetensors raises its own error types
        raise ValueError(f"cannot load a policy from {d}: {e}; it must hold policy.json and policy.safetensors") from e
    if meta.get("format") != "alice-il-policy":
        raise ValueError(f"{d / 'policy.json'} is not an alice-il policy")
    c = meta["config"]
    cfg = PolicyConfig(tuple(c["hidden"]), c["activation"], c["head"], int(c["history"]), tuple(c["hide"]))
    st = {k: v for k, v in tensors.items() if k[0] in "wb"}
    model = EnsembleMLP.from_members([st], meta["sizes"], cfg.activation)
    return LearnerPolicy(cfg, _space_from_json(meta["space"]), tensors["obs_mean"].numpy(), tensors["obs_std"].numpy(), model, meta.get("info", {}))


def new_policies(cfg: PolicyConfig, space: Space, mean: np.ndarray, std: np.ndarray, model: EnsembleMLP) -> list[LearnerPolicy]:
    """Split an S-member ensemble into S LearnerPolicy objects."""
    return [
        LearnerPolicy(cfg, space, mean[s], std[s], EnsembleMLP.from_members([model.member_state(s)], model.sizes, cfg.activation))
        for s in range(model.n_members)
    ]
