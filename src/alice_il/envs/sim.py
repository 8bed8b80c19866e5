"""Simulator access: capture and restore the full state of an environment.

``get_state(env) -> np.ndarray`` returns a flat float64 vector of the *physical* state;
``set_state(env, state, t)`` restores it and sets the time-limit step counter to ``t``, so that
stepping the same actions from a restored state reproduces observations and rewards exactly.
Implemented for classic control (CartPole, Acrobot, MountainCar, MountainCarContinuous,
Pendulum), Gymnasium MuJoCo envs (qpos | qvel | act | qacc_warmstart | time; Reacher's target
is part of qpos) and any env whose unwrapped class
defines ``get_sim_state()`` / ``set_sim_state(state)`` (our own benchmark envs do).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class SimulatorError(RuntimeError):
    """The environment offers no simulator state; the message says what to do."""


_STATE_ATTR = {  # classic control: the whole Markov state lives in `.state`
    "CartPoleEnv": "state",
    "AcrobotEnv": "state",
    "MountainCarEnv": "state",
    "Continuous_MountainCarEnv": "state",
    "PendulumEnv": "state",
}


def _is_mujoco(u: Any) -> bool:
    return hasattr(u, "data") and hasattr(u, "model") and hasattr(u.data, "qpos")


def supports_state(env: gym.Env) -> bool:
    u: Any = env.unwrapped
    return hasattr(u, "get_sim_state") or type(u).__name__ in _STATE_ATTR or _is_mujoco(u)


def get_state(env: gym.Env) -> np.ndarray:
    u: Any = env.unwrapped
    if hasattr(u, "get_sim_state"):
        return np.asarray(u.get_sim_state(), dtype=np.float64).copy()
    name = type(u).__name__
    if name in _STATE_ATTR:
        s = getattr(u, _STATE_ATTR[name])
        if s is None:
            raise SimulatorError(f"{name} has no state yet: call env.reset() before get_state")
        return np.asarray(s, dtype=np.float64).copy()
    if _is_mujoco(u):
        d = u.data
        # qacc_warmstart seeds MuJoCo's iterative constraint solver: without it a restored
        # HalfCheetah diverges from the original within a few steps
        return np.concatenate([d.qpos, d.qvel, d.act, d.qacc_warmstart, [d.time]]).astype(np.float64)
    raise SimulatorError(
        f"no simulator state for {type(u).__name__}: ALICE's state ratio and FAIL losses need "
        "one; define get_sim_state()/set_sim_state() on the env or use an env alice-il supports"
    )


def set_state(env: gym.Env, state: np.ndarray, t: int = 0) -> None:
    u: Any = env.unwrapped
    state = np.asarray(state, dtype=np.float64)
    if hasattr(u, "set_sim_state"):
        u.set_sim_state(state.copy())
    elif type(u).__name__ in _STATE_ATTR:
        name = type(u).__name__
        if name == "CartPoleEnv":
            u.state = state.copy()
            u.steps_beyond_terminated = None
        elif name in ("MountainCarEnv", "Continuous_MountainCarEnv"):
            u.state = state.astype(np.float32 if name == "Continuous_MountainCarEnv" else np.float64)
        else:
            u.state = state.copy()
    elif _is_mujoco(u):
        m, d = u.model, u.data
        nq, nv, na = m.nq, m.nv, m.na
        if len(state) != nq + 2 * nv + na + 1:
            raise SimulatorError(f"state has {len(state)} values, expected qpos|qvel|act|qacc_warmstart|time = {nq + 2 * nv + na + 1}")
        d.qpos[:] = state[:nq]
        d.qvel[:] = state[nq : nq + nv]
        if na:
            d.act[:] = state[nq + nv : nq + nv + na]
        d.qacc_warmstart[:] = state[nq + nv + na : nq + 2 * nv + na]
        d.time = state[-1]
        import mujoco

        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)  # the contact forces (cfrc_ext) an Ant observation reads, as after a step
    else:
        get_state(env)  # raises the explanatory SimulatorError
    _set_elapsed(env, t)


def _set_elapsed(env: gym.Env, t: int) -> None:
    e: Any = env
    while isinstance(e, gym.Wrapper):
        if isinstance(e, gym.wrappers.TimeLimit):
            e._elapsed_steps = int(t)  # type: ignore[assignment]
        e = e.env


_OBS_FN = ("_get_obs", "_get_ob")


def observe(env: gym.Env) -> np.ndarray:
    """The observation the env would emit in its current (e.g. just restored) state."""
    u: Any = env.unwrapped
    if hasattr(u, "sim_observation"):
        return np.asarray(u.sim_observation(), dtype=np.float32)
    name = type(u).__name__
    if name in ("CartPoleEnv", "MountainCarEnv", "Continuous_MountainCarEnv"):
        return np.asarray(u.state, dtype=np.float32)
    for fn in _OBS_FN:
        if hasattr(u, fn):
            return np.asarray(getattr(u, fn)(), dtype=np.float32)
    raise SimulatorError(f"cannot read an observation from {name} without stepping it")
