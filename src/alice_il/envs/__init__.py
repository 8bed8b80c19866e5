"""Environments: ``make`` for any Gymnasium id, simulator state access, learner-side wrappers."""

from __future__ import annotations

import difflib
import importlib
import importlib.util
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from alice_il.envs.sim import SimulatorError, get_state, observe, set_state, supports_state
from alice_il.envs.wrappers import ActionHistory, ObservationMask

__all__ = [
    "ActionHistory",
    "EnvError",
    "ObservationMask",
    "SimulatorError",
    "Space",
    "get_state",
    "make",
    "observe",
    "set_state",
    "space_of",
    "supports_state",
]


class EnvError(ValueError):
    """Unknown env id or unsupported space; the message names the fix."""


_OUR_ENV_MODULES = ("alice_il.envs.toys", "alice_il.envs.yellow_light", "alice_il.envs.mujoco")


def _register_ours() -> None:
    """Our benchmark envs register their Gymnasium ids when their module is imported."""
    for name in _OUR_ENV_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name)


def make(env_id: str, *, max_episode_steps: int | None = None, **kwargs: Any) -> gym.Env:
    """Make a Gymnasium env by id (``"CartPole-v1"`` or ``"module:EnvName-vN"``).

    ``max_episode_steps`` overrides the horizon T; other keyword arguments go to the env.
    The env emits the *full* observation: masking and action history are learner-side
    (see ``alice_il.policies``), so the expert always sees everything.
    """
    _register_ours()
    try:
        if max_episode_steps is not None:
            return gym.make(env_id, max_episode_steps=max_episode_steps, **kwargs)
        return gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        known = list(gym.registry)
        near = difflib.get_close_matches(env_id, known, n=3)
        hint = f" Did you mean {', '.join(near)}?" if near else ""
        raise EnvError(
            f"unknown or unmakeable env id {env_id!r}: {e}.{hint} Use a registered Gymnasium id "
            "or 'module:EnvName-vN' to import the module that registers it."
        ) from e


@dataclass(frozen=True)
class Space:
    """What the learner needs to know about an env's spaces."""

    obs_shape: tuple[int, ...]
    discrete: bool
    n_actions: int  # discrete: number of actions; continuous: action dimension
    low: np.ndarray | None = None
    high: np.ndarray | None = None

    @property
    def act_shape(self) -> tuple[int, ...]:
        return () if self.discrete else (self.n_actions,)

    def random_actions(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.discrete:
            return rng.integers(self.n_actions, size=n).astype(np.int64)
        assert self.low is not None and self.high is not None
        return rng.uniform(self.low, self.high, size=(n, self.n_actions)).astype(np.float32)


def space_of(env: gym.Env) -> Space:
    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, gym.spaces.Box) or len(obs.shape) != 1:
        raise EnvError(f"alice-il needs a flat Box observation space, got {obs}; flatten it first")
    if isinstance(act, gym.spaces.Discrete):
        return Space(obs.shape, True, int(act.n))
    if isinstance(act, gym.spaces.Box) and len(act.shape) == 1:
        return Space(obs.shape, False, int(act.shape[0]), act.low.astype(np.float32), act.high.astype(np.float32))
    raise EnvError(f"alice-il supports Discrete or 1-D Box action spaces, got {act}")
