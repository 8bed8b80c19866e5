"""Environments: ``make`` for any Gymnasium id, simulator state access, learner-side wrappers."""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import warnings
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
    "check_env",
    "check_env_id",
    "get_state",
    "has_time_limit",
    "make",
    "observe",
    "set_state",
    "space_of",
    "state_size",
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


def check_env_id(env_id: Any) -> None:
    """Refuse an env id that is not of the form ``EnvName-vN`` or ``module:EnvName-vN`` (a dotted
    Python module name before the one colon), before anything is imported or made."""
    if not isinstance(env_id, str) or not env_id.strip():
        raise EnvError(f"env id must be a non-empty string, got {env_id!r}")
    if ":" not in env_id:
        return
    module, _, name = env_id.partition(":")
    if not name or ":" in name or not all(part.isidentifier() for part in module.split(".")):
        raise EnvError(f"malformed env id {env_id!r}: use 'EnvName-vN' or 'module:EnvName-vN' (one colon, a dotted "
                       "Python module name before it, the registered id after it)")


def make(env_id: str, *, max_episode_steps: int | None = None, **kwargs: Any) -> gym.Env:
    """Make a Gymnasium env by id (``"CartPole-v1"`` or ``"module:EnvName-vN"``).

    ``max_episode_steps`` overrides the horizon T; other keyword arguments go to the env.
    The env emits the *full* observation: masking and action history are learner-side
    (see ``alice_il.policies``), so the expert always sees everything. Any failure (unknown id,
    a module that does not import, a keyword the env's constructor rejects) is an ``EnvError``.
    """
    check_env_id(env_id)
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
    except ImportError as e:
        raise EnvError(f"cannot import the module of env id {env_id!r}: {e}; check the 'module:EnvName-vN' spelling") from e
    except Exception as e:  # the env's own constructor (user code): a bad keyword, a bad value
        raise EnvError(
            f"cannot make env {env_id!r} with env_kwargs {kwargs}: {type(e).__name__}: {e}; "
            "check env_kwargs (passed to the env's constructor)"
        ) from e


def has_time_limit(env: gym.Env) -> bool:
    """Whether episodes of ``env`` end by themselves: a ``TimeLimit`` wrapper (the registered
    ``max_episode_steps`` or an explicit one), or a positive ``horizon`` on the unwrapped env
    (our own envs truncate there)."""
    e: Any = env
    while e is not None:
        if isinstance(e, gym.wrappers.TimeLimit):
            return True
        e = getattr(e, "env", None)
    horizon = getattr(env.unwrapped, "horizon", None)
    return bool(isinstance(horizon, int | np.integer) and not isinstance(horizon, bool) and horizon > 0)


def state_size(env: gym.Env, env_id: str) -> int | None:
    """The size of ``env``'s simulator state, read after ``reset(seed=0)`` (None without one)."""
    if not supports_state(env):
        return None
    try:
        env.reset(seed=0)
        return int(get_state(env).shape[0])
    except Exception as e:  # the env's own get_sim_state
        raise EnvError(f"env {env_id}: reading its simulator state failed: {type(e).__name__}: {e}; fix the env") from e


def _env_call(env_id: str, what: str, fn: Any) -> Any:
    try:
        return fn()
    except Exception as e:  # the env's own code
        raise EnvError(f"env {env_id} failed in {what}: {type(e).__name__}: {e}; fix the env") from e


def _check_obs(env_id: str, what: str, obs: Any, shape: tuple[int, ...]) -> np.ndarray:
    x = np.asarray(obs)
    if x.shape != shape or x.dtype.kind not in "biuf":
        raise EnvError(
            f"env {env_id} returned an observation of shape {x.shape} (dtype {x.dtype}) from {what}, "
            f"but its observation space has shape {shape}; fix the env or its observation_space"
        )
    if not np.all(np.isfinite(x)):
        raise EnvError(f"env {env_id} returned a non-finite observation from {what}: {x.tolist()}; fix the env")
    return x.astype(np.float32)


def check_env(env: gym.Env, env_id: str, *, resets: int = 1, steps: int = 5) -> np.ndarray:
    """Reset ``env`` ``resets`` times (seeds 0, 1, ...) and take ``steps`` seeded random actions;
    raise ``EnvError`` unless every observation has the observation space's shape and is finite,
    every reward is finite and ``step`` returns the Gymnasium 5-tuple. Returns the observations."""
    with warnings.catch_warnings():  # Gymnasium's passive checker would warn first about what we refuse
        warnings.simplefilter("ignore")
        return _probe_env(env, env_id, resets, steps)


def _probe_env(env: gym.Env, env_id: str, resets: int, steps: int) -> np.ndarray:
    shape = tuple(env.observation_space.shape or ())
    seen = [_check_obs(env_id, "reset", _env_call(env_id, "reset", lambda i=i: env.reset(seed=i)[0]), shape)
            for i in range(resets)]
    env.action_space.seed(0)
    for t in range(steps):
        out = _env_call(env_id, "step", lambda: env.step(env.action_space.sample()))
        if not isinstance(out, tuple) or len(out) != 5:
            raise EnvError(f"env {env_id}: step must return (obs, reward, terminated, truncated, info); fix the env")
        seen.append(_check_obs(env_id, f"step {t + 1}", out[0], shape))
        if not np.isfinite(_env_call(env_id, f"step {t + 1} (reward)", lambda o=out: float(o[1]))):
            raise EnvError(f"env {env_id} returned a non-finite reward {out[1]!r} at step {t + 1}; fix the env")
        if out[2] or out[3]:
            _env_call(env_id, "reset", lambda: env.reset(seed=resets))
    return np.stack(seen)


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
        if int(act.start) != 0:
            raise EnvError(f"the action space {act} numbers its actions from {int(act.start)}: alice-il's learners and "
                           f"labels number them from 0, so give the env a Discrete({int(act.n)}) action space (shift "
                           "the actions inside the env)")
        return Space(obs.shape, True, int(act.n))
    if isinstance(act, gym.spaces.Box) and len(act.shape) == 1:
        if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
            raise EnvError(f"the action space {act} has infinite bounds: continuous learners act inside the bounds "
                           "(a tanh squash), so give the env an action_space with finite bounds (the actuators' "
                           "real limits)")
        if np.any(act.low >= act.high):
            raise EnvError(f"the action space {act} has a bound with low >= high; give every action a range low < high")
        return Space(obs.shape, False, int(act.shape[0]), act.low.astype(np.float32), act.high.astype(np.float32))
    raise EnvError(f"alice-il supports Discrete or 1-D Box action spaces, got {act}")
