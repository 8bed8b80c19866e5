"""The ``Expert`` type, the exported MLP forward pass, and evaluation. No SB3 imports here."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from alice_il.envs import Space, make
from alice_il.types import ExpertError

Forward = Callable[[np.ndarray], np.ndarray]

#: How the last layer's output becomes an action. ``argmax``: discrete (PPO/A2C logits, DQN Q
#: values). ``clip``: Gaussian mean clipped to the bounds (PPO/A2C continuous). ``tanh_rescale``:
#: tanh then affine map of [-1, 1] onto [low, high] (SAC, TD3).
HEADS = ("argmax", "clip", "tanh_rescale")


def _np_gelu(x: np.ndarray) -> np.ndarray:
    from scipy.special import erf

    return (0.5 * x * (1.0 + erf(x / np.sqrt(2.0)))).astype(np.float32)


#: Activations of the exported forward pass (NumPy).
ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0, out=x),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))).astype(np.float32),
    "gelu": _np_gelu,
    "silu": lambda x: (x / (1.0 + np.exp(-x))).astype(np.float32),
    "leaky_relu": lambda x: np.where(x > 0, x, np.float32(0.01) * x),
    "sigmoid": lambda x: (1.0 / (1.0 + np.exp(-x))).astype(np.float32),
    "identity": lambda x: x,
}


#: How the exported forward pass computes. ``numpy`` (the default, and every shipped expert): NumPy
#: float32, within a few float32 ulps of SB3's ``predict``. ``torch``: SB3's own torch operations
#: (``F.linear``, torch activations and ``tanh``, a ``Categorical``'s probabilities for
#: ``argmax_of = "probs"``), so the actions equal ``predict``'s bit for bit (``alice-il expert export``).
BACKENDS = ("numpy", "torch")
#: The torch activations of the ``torch`` backend (SB3's modules, as functions).
TORCH_ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "tanh": torch.tanh,
    "relu": torch.relu,
    "elu": torch.nn.functional.elu,
    "gelu": torch.nn.functional.gelu,
    "silu": torch.nn.functional.silu,
    "leaky_relu": torch.nn.functional.leaky_relu,
    "sigmoid": torch.sigmoid,
    "identity": lambda x: x,
}


@dataclass(frozen=True)
class Expert:
    """A deterministic expert: a labelling oracle ``label(obs)`` and a ``Policy`` (``act``).

    Two experts are equal when their env and id are equal.
    """

    env_id: str
    id: str
    card: dict[str, Any] = field(compare=False, repr=False)
    space: Space = field(compare=False)
    history: int = 0
    _forward: Forward = field(kw_only=True, repr=False, compare=False)

    def label(self, obs: np.ndarray) -> np.ndarray:
        """Expert actions for a batch: (n, *obs_shape) -> (n,) int64 or (n, act_dim) float32."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape[1:] != self.space.obs_shape or obs.ndim != 1 + len(self.space.obs_shape):
            raise ExpertError(
                f"{self.env_id} expert expects a batch of observations of shape (n, "
                f"{', '.join(map(str, self.space.obs_shape))}), got {obs.shape}; "
                "for a single observation pass obs[None]"
            )
        out = np.asarray(self._forward(obs))
        if self.space.discrete:
            return out.astype(np.int64).reshape(len(obs))
        assert self.space.low is not None and self.space.high is not None
        out = out.astype(np.float32).reshape(len(obs), self.space.n_actions)
        return np.clip(out, self.space.low, self.space.high)

    def act(
        self, obs: np.ndarray, prev_actions: np.ndarray | None = None, t: np.ndarray | None = None
    ) -> np.ndarray:
        """``Policy`` protocol: the expert reads neither previous actions nor time."""
        return self.label(obs)


def _int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _network_problem(network: Any, obs_norm: Any) -> str | None:
    if not isinstance(network, dict):
        return f"network must be a dict, got {network!r}"
    n, sizes = network.get("n_layers"), network.get("sizes")
    if network.get("activation") not in ACTIVATIONS:
        return f"unknown activation {network.get('activation')!r}; known: {', '.join(ACTIVATIONS)}"
    if network.get("head") not in HEADS:
        return f"unknown head {network.get('head')!r}; known: {', '.join(HEADS)}"
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        return f"network.n_layers must be an integer >= 1, got {n!r}"
    if not (isinstance(sizes, list) and len(sizes) == n + 1 and all(_int(k) and k >= 1 for k in sizes)):
        return f"network.sizes must list n_layers + 1 = {n + 1} positive integers, got {sizes!r}"
    if network.get("backend", "numpy") not in BACKENDS:
        return f"unknown network.backend {network.get('backend')!r}; known: {', '.join(BACKENDS)}"
    if network.get("argmax_of", "logits") not in ("logits", "probs"):
        return f"network.argmax_of must be 'logits' or 'probs', got {network.get('argmax_of')!r}"
    if obs_norm is not None and not (
        isinstance(obs_norm, dict) and all(isinstance(obs_norm.get(k), int | float) for k in ("clip", "epsilon"))
    ):
        return f"obs_norm must be null or {{'clip': number, 'epsilon': number}}, got {obs_norm!r}"
    return None


def check_network(tensors: dict[str, torch.Tensor], network: Any, obs_norm: Any, where: str = "") -> None:
    """Raise ``ExpertError`` unless ``network`` (a card's entry) is well formed and ``tensors``
    holds the finite tensors it describes, with the shapes its ``sizes`` imply (and obs_var >= 0)."""
    bad = _network_problem(network, obs_norm)
    if bad is None:
        sizes, head = network["sizes"], network["head"]
        want: dict[str, tuple[int, ...]] = {}
        for i in range(network["n_layers"]):
            want[f"layers.{i}.weight"] = (sizes[i + 1], sizes[i])
            want[f"layers.{i}.bias"] = (sizes[i + 1],)
        if obs_norm is not None:
            want["obs_mean"] = want["obs_var"] = (sizes[0],)
        if head != "argmax":
            want["action_low"] = want["action_high"] = (sizes[-1],)
        for k, shape in want.items():
            if k not in tensors:
                bad = f"tensor {k} is missing, but the card's network needs it with shape {shape}"
                break
            if tuple(tensors[k].shape) != shape:
                bad = f"tensor {k} has shape {tuple(tensors[k].shape)}, but the card's network implies {shape}"
                break
            if not bool(torch.isfinite(tensors[k]).all()):
                bad = f"tensor {k} holds NaN or inf"
                break
        if bad is None and obs_norm is not None and bool((tensors["obs_var"] < 0).any()):
            bad = "tensor obs_var has negative entries"
    if bad is not None:
        raise ExpertError(f"expert {where}{' ' if where else ''}weights and card disagree: {bad}; re-export the expert")


def mlp_forward(
    tensors: dict[str, torch.Tensor], network: dict[str, Any], obs_norm: dict[str, Any] | None
) -> Forward:
    """The exported actor as a batched numpy function.

    ``tensors``: ``layers.{i}.weight`` / ``layers.{i}.bias`` for i in 0..n_layers-1, the
    activation applied after every layer but the last; ``obs_mean`` / ``obs_var`` (float64) when
    ``obs_norm`` = {"clip", "epsilon"} is given (SB3 ``VecNormalize``); ``action_low`` /
    ``action_high`` for continuous heads. Arithmetic mirrors SB3 so actions match its ``predict``.
    """
    check_network(tensors, network, obs_norm)
    if network.get("backend", "numpy") == "torch":
        return _torch_forward(tensors, network, obs_norm)
    n_layers, head = int(network["n_layers"]), network["head"]
    act = ACTIVATIONS[network["activation"]]
    layers = [
        (tensors[f"layers.{i}.weight"].float().numpy().T.copy(), tensors[f"layers.{i}.bias"].float().numpy())
        for i in range(n_layers)
    ]
    mean = var = None
    if obs_norm is not None:
        mean, var = tensors["obs_mean"].double().numpy(), tensors["obs_var"].double().numpy()
    low = tensors["action_low"].float().numpy() if head != "argmax" else None
    high = tensors["action_high"].float().numpy() if head != "argmax" else None

    def forward(obs: np.ndarray) -> np.ndarray:
        # NumPy, not torch: for the small batches of a roll-out step torch's per-op overhead
        # dominates (≈ 4× slower here); float32 throughout, as SB3's forward.
        if obs_norm is not None:
            obs = np.clip(
                (obs - mean) / np.sqrt(var + obs_norm["epsilon"]), -obs_norm["clip"], obs_norm["clip"]
            )
        x = np.asarray(obs, dtype=np.float32)
        for i, (w, b) in enumerate(layers):
            x = x @ w
            x += b
            if i < n_layers - 1:
                x = act(x)
        if head == "argmax":
            return x.argmax(axis=1).astype(np.int64)
        assert low is not None and high is not None
        if head == "tanh_rescale":
            return low + (0.5 * (np.tanh(x) + 1.0) * (high - low))
        return np.clip(x, low, high)

    return forward


def _torch_forward(
    tensors: dict[str, torch.Tensor], network: dict[str, Any], obs_norm: dict[str, Any] | None
) -> Forward:
    """The ``torch`` backend: SB3's operations in SB3's order. Observations are normalised in
    float64 NumPy then cast to float32 (``VecNormalize.normalize_obs``); the layers, activations and
    ``tanh`` run in torch; actions are rescaled or clipped in NumPy (``predict``'s
    ``unscale_action`` / ``np.clip``)."""
    n_layers, head = int(network["n_layers"]), network["head"]
    act = TORCH_ACTIVATIONS[network["activation"]]
    layers = [(tensors[f"layers.{i}.weight"].float(), tensors[f"layers.{i}.bias"].float()) for i in range(n_layers)]
    mean = var = None
    if obs_norm is not None:
        mean, var = tensors["obs_mean"].double().numpy(), tensors["obs_var"].double().numpy()
    low = tensors["action_low"].float().numpy() if head != "argmax" else None
    high = tensors["action_high"].float().numpy() if head != "argmax" else None
    probs = network.get("argmax_of", "logits") == "probs"

    def forward(obs: np.ndarray) -> np.ndarray:
        if obs_norm is not None:
            obs = np.clip(
                (obs - mean) / np.sqrt(var + obs_norm["epsilon"]), -obs_norm["clip"], obs_norm["clip"]
            ).astype(np.float32)
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs)).float()
            for i, (w, b) in enumerate(layers):
                x = torch.nn.functional.linear(x, w, b)
                if i < n_layers - 1:
                    x = act(x)
            if head == "argmax":
                if probs:  # a Categorical's mode: argmax of its (normalised) probabilities
                    x = torch.distributions.Categorical(logits=x).probs
                return x.argmax(dim=1).numpy().astype(np.int64)
            if head == "tanh_rescale":
                x = torch.tanh(x)
            y = x.numpy()
        assert low is not None and high is not None
        if head == "tanh_rescale":
            return low + (0.5 * (y + 1.0) * (high - low))
        return np.clip(y, low, high)

    return forward


def evaluate(
    expert: Expert, episodes: int, seed: int = 10_000, visited: list[np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths of ``episodes`` deterministic episodes (episode i reset with seed + i).

    If ``visited`` is given, every observation the expert acted on is appended to it.
    """
    env = make(expert.env_id)
    returns, lengths = np.zeros(episodes), np.zeros(episodes, dtype=np.int64)
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            done = False
            while not done:
                x = np.asarray(obs, dtype=np.float32)[None]
                if visited is not None:
                    visited.append(x)
                a = expert.label(x)[0]
                obs, r, term, trunc, _ = env.step(int(a) if expert.space.discrete else a)
                returns[i] += float(r)
                lengths[i] += 1
                done = term or trunc
    finally:
        env.close()
    return returns, lengths
