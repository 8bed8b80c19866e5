"""Typed, validated data for imitation learning.

Shapes (T = number of steps in a trajectory, A = action shape, O = observation shape):

* ``obs``      (T + 1, *O) float32 — observations, including the one after the last action.
* ``acts``     (T, *A)           — actions *executed* (int64 for discrete, float32 for continuous).
* ``labels``   (T, *A)           — the expert's *intended* action at each step; equals ``acts``
  unless the demonstrator was noisy.
* ``rews``     (T,) float32.
* ``terminated`` / ``truncated``: how the episode ended (bool each).
* ``states``   (T + 1, S) float64 or ``None`` — simulator states (see ``alice_il.envs.sim``),
  aligned with ``obs``; needed by ALICE's state-level density ratio and the FAIL losses.

A ``Policy`` is anything with ``history: int`` (how many previous actions it reads) and
``act(obs, prev_actions, t) -> actions`` on batches: ``obs`` (n, *O), ``prev_actions``
(n, history, *A) with the most recent action first (zeros before the episode's first step),
``t`` (n,) int64 time steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


class ExpertError(ValueError):
    """An expert cannot be loaded, trained or queried; the message names the problem and the fix
    (``alice_il.experts.ExpertError``; defined here, so a refusal is reported without importing one)."""


class DataError(ValueError):
    """Raised when demonstration data is inconsistent; the message names the fix."""


class ConfigError(ValueError):
    """A bad configuration value or key; the message names the field, the value and the fix.

    Re-exported as ``alice_il.experiments.config.ConfigError``; defined here so that every layer
    (algorithm configs included) raises the one error type through ``check_range``.
    """


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


def check_range(
    name: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    integer: bool = False,
    lo_open: bool = False,
    hi_open: bool = False,
    fix: str = "",
) -> None:
    """Raise ``ConfigError`` unless ``value`` is a finite number (an integer if ``integer``) in
    the range from ``lo`` to ``hi`` (either may be None; ``lo_open``/``hi_open`` exclude the end).

    The one-line message names ``name``, the bad value and the valid range (then ``fix``), e.g.
    ``run.lr must be a finite number > 0, got nan``.
    """
    number = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool | np.bool_)
    ok = number and (not integer or isinstance(value, int | np.integer)) and math.isfinite(float(value))
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if ok:
        return
    kind = "an integer" if integer else "a finite number"
    if lo is not None and hi is not None:
        rng = f"{kind} in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}"
    elif lo is not None:
        rng = f"{kind} {'>' if lo_open else '>='} {_fmt(lo)}"
    elif hi is not None:
        rng = f"{kind} {'<' if hi_open else '<='} {_fmt(hi)}"
    else:
        rng = kind
    raise ConfigError(f"{name} must be {rng}, got {value!r}" + (f"; {fix}" if fix else ""))


#: A fit's returned weights and its input scaling (``algorithms.fit.FitConfig``, ``RunConfig``): here, below
#: both, so checking a run's settings imports no learner (no torch).
CHECKPOINTS = ("best-val", "final")
STANDARDIZE = ("feature", "global", "none")


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> None:
    """Raise ``ConfigError`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")


def action_problem(acts: Any, n: int, space: Any) -> str | None:
    """Why ``acts`` is not a batch of ``n`` valid actions for ``space`` (an ``envs.Space``), or None.

    Valid: numbers of shape ``(n, *space.act_shape)`` (any shape of that size), finite; discrete:
    whole numbers in ``0 .. n_actions - 1``; continuous: within ``[low, high]`` (1e-4 of the range
    of slack for float rounding).
    """
    a = np.asarray(acts)
    want = (n, *space.act_shape)
    if a.dtype.kind not in "biuf":
        return f"dtype {a.dtype} (not numbers)"
    if a.size != math.prod(want):
        return f"shape {a.shape}, expected {want}"
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        return f"non-finite values (e.g. {a.reshape(-1)[~np.isfinite(a.reshape(-1))][0]})"
    if a.size == 0:
        return None
    if space.discrete:
        if (a.dtype.kind == "f" and not np.all(a == np.round(a))) or a.min() < 0 or a.max() >= space.n_actions:
            return f"values {a.reshape(-1)[:5].tolist()}, not actions in 0..{space.n_actions - 1}"
        return None
    low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    slack = 1e-4 * np.where(np.isfinite(high - low), high - low, 0.0) + 1e-6
    a2 = a.reshape(want).astype(np.float64)
    if np.any(a2 < low - slack) or np.any(a2 > high + slack):
        return f"values outside the action bounds [{low.tolist()}, {high.tolist()}] (e.g. {a2.reshape(-1)[:3].tolist()})"
    return None


@runtime_checkable
class Policy(Protocol):
    @property
    def history(self) -> int: ...

    def act(self, obs: np.ndarray, prev_actions: np.ndarray, t: np.ndarray) -> np.ndarray: ...


def _check_finite(name: str, x: np.ndarray) -> None:
    if x.dtype.kind == "f" and not np.all(np.isfinite(x)):
        bad = int(np.argwhere(~np.isfinite(x.reshape(len(x), -1)))[0][0]) if len(x) else 0
        raise DataError(
            f"{name} contains NaN or inf (first at step {bad}); clean or re-collect the data"
        )


@dataclass(frozen=True, kw_only=True)
class Trajectory:
    obs: np.ndarray
    acts: np.ndarray
    labels: np.ndarray
    rews: np.ndarray
    terminated: bool
    truncated: bool
    states: np.ndarray | None = None

    def __post_init__(self) -> None:
        obs = np.asarray(self.obs)
        acts = np.asarray(self.acts)
        labels = np.asarray(self.labels)
        rews = np.asarray(self.rews)
        if obs.ndim < 2:
            raise DataError(f"obs must have shape (T + 1, *obs_shape), got {obs.shape}")
        n = len(acts)
        if n < 1:
            raise DataError("a trajectory needs at least one action")
        if len(obs) != n + 1:
            raise DataError(
                f"obs has {len(obs)} rows but acts has {n}: obs must hold T + 1 = {n + 1} "
                "observations (include the final observation)"
            )
        if labels.shape != acts.shape:
            raise DataError(f"labels shape {labels.shape} != acts shape {acts.shape}")
        if rews.shape != (n,):
            raise DataError(f"rews must have shape ({n},), got {rews.shape}")
        if obs.dtype.kind != "f":
            raise DataError(f"obs must be floating point, got dtype {obs.dtype}")
        if acts.dtype.kind not in "iuf" or labels.dtype.kind != acts.dtype.kind:
            raise DataError(
                f"acts/labels must be integer (discrete) or float (continuous) of one kind, "
                f"got {acts.dtype} / {labels.dtype}"
            )
        for name, x in (("obs", obs), ("acts", acts), ("labels", labels), ("rews", rews)):
            _check_finite(name, x)
        object.__setattr__(self, "obs", obs.astype(np.float32, copy=False))
        object.__setattr__(self, "rews", rews.astype(np.float32, copy=False))
        if acts.dtype.kind == "f":
            object.__setattr__(self, "acts", acts.astype(np.float32, copy=False))
            object.__setattr__(self, "labels", labels.astype(np.float32, copy=False))
        else:
            object.__setattr__(self, "acts", acts.astype(np.int64, copy=False))
            object.__setattr__(self, "labels", labels.astype(np.int64, copy=False))
        if self.states is not None:
            states = np.asarray(self.states, dtype=np.float64)
            if states.ndim != 2 or len(states) != n + 1:
                raise DataError(
                    f"states must have shape (T + 1, state_dim) = ({n + 1}, S), got {states.shape}"
                )
            _check_finite("states", states)
            object.__setattr__(self, "states", states)
        for arr in (self.obs, self.acts, self.labels, self.rews, self.states):
            if arr is not None:
                arr.flags.writeable = False

    def __len__(self) -> int:
        return len(self.acts)

    @property
    def ret(self) -> float:
        return float(self.rews.sum())

    @property
    def discrete(self) -> bool:
        return self.acts.dtype.kind in "iu"


@dataclass(frozen=True, kw_only=True)
class Transitions:
    """Flattened steps of many trajectories: row i is step ``t[i]`` of trajectory ``traj[i]``.

    ``obs``/``next_obs`` (N, *O); ``acts``/``labels`` (N, *A); ``prev_acts`` (N, k, *A)
    (the k previous *executed* actions, most recent first, zeros before the start);
    ``t`` (N,) int64; ``traj`` (N,) int64; ``states``/``next_states`` (N, S) or None.
    """

    obs: np.ndarray
    acts: np.ndarray
    labels: np.ndarray
    next_obs: np.ndarray
    prev_acts: np.ndarray
    t: np.ndarray
    traj: np.ndarray
    states: np.ndarray | None = None
    next_states: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.obs)
        for name in ("acts", "labels", "next_obs", "prev_acts", "t", "traj"):
            if len(getattr(self, name)) != n:
                raise DataError(f"Transitions.{name} has {len(getattr(self, name))} rows, expected {n}")
        for name in ("states", "next_states"):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise DataError(f"Transitions.{name} has {len(v)} rows, expected {n}")

    def __len__(self) -> int:
        return len(self.obs)


def check_trajectories(
    trajs: Sequence[Trajectory], space: Any, where: str = "demonstrations", state_dim: int | None = None
) -> None:
    """Raise ``DataError`` unless every trajectory fits ``space`` (an ``envs.Space``): observation
    shape, discrete vs continuous actions, executed actions and labels valid for the env, and
    (given the env's ``state_dim``) simulator states of that size."""
    if not trajs:
        raise DataError(f"{where}: no trajectories given; collect at least one demonstration")
    kind = "discrete" if space.discrete else "continuous"
    for i, tr in enumerate(trajs):
        if tr.obs.shape[1:] != tuple(space.obs_shape):
            raise DataError(
                f"{where}: trajectory {i} has observations of shape {tr.obs.shape[1:]}, but the env's are "
                f"{tuple(space.obs_shape)}; use demonstrations collected on this env"
            )
        if tr.discrete != space.discrete:
            raise DataError(
                f"{where}: trajectory {i} has {'integer' if tr.discrete else 'float'} actions, but the env's "
                f"actions are {kind}; use demonstrations collected on this env"
            )
        for name in ("acts", "labels"):
            bad = action_problem(getattr(tr, name), len(tr), space)
            if bad:
                raise DataError(f"{where}: trajectory {i} {name} have {bad}; use demonstrations collected on this env")
        if tr.states is not None and state_dim is not None and tr.states.shape[1] != state_dim:
            raise DataError(
                f"{where}: trajectory {i} has simulator states of size {tr.states.shape[1]}, but the env's are "
                f"{state_dim}; use demonstrations collected on this env"
            )


def previous_actions(acts: np.ndarray, k: int) -> np.ndarray:
    """(T, *A) executed actions -> (T, k, *A): row t holds a_{t-1}, ..., a_{t-k} (zeros before 0)."""
    T = len(acts)
    out = np.zeros((T, k) + acts.shape[1:], dtype=acts.dtype)
    for j in range(1, k + 1):
        if j < T:
            out[j:, j - 1] = acts[: T - j]
    return out


def flatten(trajs: list[Trajectory], history: int = 0) -> Transitions:
    """Concatenate trajectories into Transitions, with ``history`` previous actions per row."""
    if not trajs:
        raise DataError("no trajectories given")
    has_states = all(tr.states is not None for tr in trajs)
    return Transitions(
        obs=np.concatenate([tr.obs[:-1] for tr in trajs]),
        acts=np.concatenate([tr.acts for tr in trajs]),
        labels=np.concatenate([tr.labels for tr in trajs]),
        next_obs=np.concatenate([tr.obs[1:] for tr in trajs]),
        prev_acts=np.concatenate([previous_actions(tr.acts, history) for tr in trajs]),
        t=np.concatenate([np.arange(len(tr), dtype=np.int64) for tr in trajs]),
        traj=np.concatenate([np.full(len(tr), i, dtype=np.int64) for i, tr in enumerate(trajs)]),
        states=np.concatenate([tr.states[:-1] for tr in trajs]) if has_states else None,  # type: ignore[index]
        next_states=np.concatenate([tr.states[1:] for tr in trajs]) if has_states else None,  # type: ignore[index]
    )
