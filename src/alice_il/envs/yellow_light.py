"""Yellow light: the paper's self-driving example (docs/concepts/regimes.md, "The yellow light") as a Gymnasium env.

A car drives toward a traffic light; the light turns yellow at a random time; the car either
stops before the line or goes through. Actions: 0 = throttle, 1 = brake. Registered as
``alice_il/YellowLight-v0`` (kwargs ``horizon``, ``clear_hazard``); scripted expert
``alice_il.envs.yellow_light:expert``. Full description and measured numbers: docs/envs/yellow-light.md.

**Dynamics** (time step dt = 0.5 s). Distance to the stop line d (m, negative once past it),
speed v ∈ [0, 14] m/s. Throttle accelerates at 2 m/s² up to 14 m/s, brake decelerates at
4 m/s² down to 0; d decreases by the mean speed of the step (trapezoid). Each episode starts
at speed 14 m/s (cruising), d₀ ~ U(40, 110) m, light green. The light turns yellow at
t_y ~ U{0, …, 10}, stays yellow 6 steps (3 s), red 16 steps (8 s), then green for the rest of
the episode (horizon 60 steps). Pedestrians cross in front of the car from the second red step
until L steps after the light turns green again, L ~ Geometric(``clear_hazard`` = 0.2) on
{0, 1, …} capped at 15: the crosswalk occupancy is the *pedestrian signal*.

**Observation** (float32, index: meaning): 0 d/100; 1 v/14; 2-4 light one-hot (green, yellow,
red); 5 steps since the light last changed, capped at 10, / 10 (the light's timing; the start
counts as a change); 6 crosswalk occupied (0/1); 7 previous pedal (1 = braked on the previous step; 0 at
the start). The expert reads all of it; learners see the view the run configures
(``LEARNER_HIDE`` hides speed, crosswalk and pedal — see below).

**Expert** (``decide``), with slack = d − (distance to stop if braking from now on):
past the line → throttle; green → throttle, unless pedestrians are in the crosswalk and a stop
before the line is possible (then brake — the stopped car waits for them); yellow or red:
*hysteresis* — if it braked on the previous step it keeps braking while a stop before the line
is possible (slack ≥ 0); otherwise it stops if it can do so with a 4 m margin (slack ≥ 4),
goes if it can reach the line before the yellow ends (the light's timing), and else brakes if
it still can stop. With these numbers every car that cannot stop comfortably can clear on
yellow, so the expert never runs a red light nor enters an occupied crosswalk (tested).

**Reward** per step: progress (d_t − d_{t+1}) / (14 · dt) ∈ [0, 1]; −10 for crossing the stop
line on red; −10 for crossing it while pedestrians are in the crosswalk; −1 for every step
spent stopped (v < 0.1) on green with an empty crosswalk (needless stopping) or stopped inside
the intersection (−12 m < d ≤ 0).

**Latching** (the learner view ``LEARNER_HIDE`` = (1, 6, 7): distance, light and its timer —
a camera that sees neither the speedometer, nor the pedestrians below the bonnet, nor the
pedal). The expert's release after the red is delayed by the pedestrians' memoryless clearing
time. BC+H (``history = 1``) reads its previous action: on the demonstrations "braked last step"
predicts "brake" everywhere except at the one release step of each stop, where the probability
of releasing *now* given "still braking" is the hazard 0.2 < ½ at every time step, so its best
fit never releases: once braking, it keeps braking through the green (low held-out error, large
on-policy mismatch). The timer saturates at 10 steps, so a car still waiting long after green
looks like the demonstrations' long waits (where the hazard is the same) rather than like
something new the network might extrapolate to. BC cannot tell waiting from just-released (the car creeps only 0.25 m in
the first step), so its probability of "throttle" at a given time since green is the *CDF* of
the clearing time and it releases at the median — early for some crossings, never stuck.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np

THROTTLE, BRAKE = 0, 1
GREEN, YELLOW, RED = 0, 1, 2
OBS_DIM = 8
D, V, G, Y, R, SINCE, CROSSWALK, PEDAL = range(OBS_DIM)
LEARNER_HIDE = (V, CROSSWALK, PEDAL)
"""Observation indices the latching preset hides from the learner (speed, crosswalk, pedal)."""


@dataclass(frozen=True)
class Params:
    """Constants of the env (see the module docstring)."""

    dt: float = 0.5
    v_max: float = 14.0
    accel: float = 2.0
    decel: float = 4.0
    yellow: int = 6
    red: int = 16
    width: float = 12.0
    margin: float = 4.0
    d0: tuple[float, float] = (40.0, 110.0)
    t_yellow: tuple[int, int] = (0, 10)
    clear_hazard: float = 0.2
    clear_cap: int = 15
    walk_delay: int = 1
    red_penalty: float = 10.0
    ped_penalty: float = 10.0
    stop_penalty: float = 1.0
    timer_cap: int = 10


DEFAULT = Params()


def light_at(t: int, t_yellow: int, p: Params = DEFAULT) -> tuple[int, int]:
    """(phase, steps since the light last changed) at step t."""
    y_end = t_yellow + p.yellow
    r_end = y_end + p.red
    if t < t_yellow:
        return GREEN, t
    if t < y_end:
        return YELLOW, t - t_yellow
    if t < r_end:
        return RED, t - y_end
    return GREEN, t - r_end


def crosswalk_at(t: int, t_yellow: int, lag: int, p: Params = DEFAULT) -> bool:
    """Pedestrians in the crosswalk: from the second red step until ``lag`` steps after green."""
    red_start = t_yellow + p.yellow
    return red_start + p.walk_delay <= t < red_start + p.red + lag


def _speeds(v: np.ndarray, change: float, n: int, clamp: Any, bound: float) -> np.ndarray:
    """(..., n + 1): v and the speeds after each of n steps of ``change``, each clamped at
    ``bound`` (``clamp`` is np.minimum or np.maximum; v itself is not). The additions run left to
    right, so these are the floats of stepping and clamping one step at a time (a clamped speed
    stays clamped)."""
    u = np.asarray(v, dtype=np.float64)[..., None]
    after = np.add.accumulate(np.concatenate([u, np.full(u.shape[:-1] + (n,), change)], axis=-1), axis=-1)[..., 1:]
    return np.concatenate([u, clamp(after, bound)], axis=-1)


def _step_lengths(u: np.ndarray, p: Params) -> np.ndarray:
    """Distance covered in each step between consecutive speeds (trapezoid)."""
    return 0.5 * (u[..., :-1] + u[..., 1:]) * p.dt


def stop_distance(v: np.ndarray, p: Params = DEFAULT) -> np.ndarray:
    """Distance covered braking from speed v to rest under the discrete dynamics."""
    u = _speeds(v, -p.decel * p.dt, math.ceil(p.v_max / (p.decel * p.dt)) + 1, np.maximum, 0.0)
    return np.add.accumulate(_step_lengths(u, p), axis=-1)[..., -1]  # left to right, as a running sum


def steps_to_line(d: np.ndarray, v: np.ndarray, p: Params = DEFAULT, max_steps: int = 12) -> np.ndarray:
    """Steps to reach the stop line at full throttle (max_steps + 1 if not within max_steps)."""
    u = _speeds(v, p.accel * p.dt, max_steps, np.minimum, p.v_max)
    seq = np.concatenate([np.asarray(d, dtype=np.float64)[..., None], _step_lengths(u, p)], axis=-1)
    reached = np.subtract.accumulate(seq, axis=-1)[..., 1:] <= 0  # distance left after steps 1..max_steps
    return np.where(reached.any(axis=-1), reached.argmax(axis=-1) + 1, max_steps + 1).astype(np.int64)


def decide(d: np.ndarray, v: np.ndarray, phase: np.ndarray, since: np.ndarray, crosswalk: np.ndarray,
           prev: np.ndarray, p: Params = DEFAULT) -> np.ndarray:
    """The expert's action for batches of (distance, speed, light phase, steps since change,
    crosswalk occupied, previous action) — see the module docstring."""
    d = np.asarray(d, dtype=np.float64)
    slack = d - stop_distance(v, p)
    can_stop = slack >= 0
    remaining = np.where(np.asarray(phase) == YELLOW, p.yellow - np.asarray(since), 0)
    can_clear = steps_to_line(d, v, p) <= remaining
    fresh = np.where(slack >= p.margin, BRAKE, np.where(can_clear, THROTTLE, np.where(can_stop, BRAKE, THROTTLE)))
    committed = np.where(can_stop, BRAKE, THROTTLE)
    stopping = np.where(np.asarray(prev) == BRAKE, committed, fresh)
    green = np.where((np.asarray(crosswalk) > 0.5) & can_stop, BRAKE, THROTTLE)
    act = np.where(np.asarray(phase) == GREEN, green, stopping)
    return np.where(d <= 0, THROTTLE, act).astype(np.int64)


def expert(obs: np.ndarray) -> np.ndarray:
    """Scripted expert on observation batches (n, 8) -> actions (n,)."""
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim == 1:
        obs = obs[None]
    return decide(obs[:, D] * 100.0, obs[:, V] * DEFAULT.v_max, np.argmax(obs[:, G : R + 1], axis=1),
                  np.round(obs[:, SINCE] * 10.0).astype(np.int64), obs[:, CROSSWALK], np.round(obs[:, PEDAL]))


class YellowLightEnv(gym.Env):
    """The yellow-light env with exact simulator state ``[d, v, t, prev, t_yellow, lag]``."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, horizon: int = 60, clear_hazard: float = DEFAULT.clear_hazard) -> None:
        if not 0 < clear_hazard <= 1:
            raise ValueError(f"clear_hazard must be in (0, 1], got {clear_hazard}")
        self.p = replace(DEFAULT, clear_hazard=float(clear_hazard))
        self.horizon = int(horizon)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self._d = self._v = 0.0
        self._t = self._prev = self._ty = self._lag = 0

    def sim_observation(self) -> np.ndarray:
        phase, since = light_at(self._t, self._ty, self.p)
        obs = np.zeros(OBS_DIM, dtype=np.float32)
        obs[D], obs[V] = self._d / 100.0, self._v / self.p.v_max
        obs[G + phase] = 1.0
        obs[SINCE] = min(since, self.p.timer_cap) / 10.0
        obs[CROSSWALK] = float(crosswalk_at(self._t, self._ty, self._lag, self.p))
        obs[PEDAL] = float(self._prev)
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        r, p = self.np_random, self.p
        self._d, self._v = float(r.uniform(*p.d0)), p.v_max
        self._t, self._prev = 0, THROTTLE
        self._ty = int(r.integers(p.t_yellow[0], p.t_yellow[1] + 1))
        self._lag = min(int(r.geometric(p.clear_hazard)) - 1, p.clear_cap)
        return self.sim_observation(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = int(action)
        if a not in (THROTTLE, BRAKE):
            raise ValueError(f"action must be 0 (throttle) or 1 (brake), got {action!r}")
        p = self.p
        phase, _ = light_at(self._t, self._ty, p)
        occupied = crosswalk_at(self._t, self._ty, self._lag, p)
        d, v = self._d, self._v
        v2 = min(max(v + (p.accel if a == THROTTLE else -p.decel) * p.dt, 0.0), p.v_max)
        d2 = d - 0.5 * (v + v2) * p.dt
        crossed = d > 0 >= d2
        ran_red = crossed and phase == RED
        ped_conflict = crossed and occupied
        stopped = v2 < 0.1
        needless = stopped and phase == GREEN and not occupied
        inside = stopped and -p.width < d2 <= 0
        reward = ((d - d2) / (p.v_max * p.dt) - p.red_penalty * ran_red - p.ped_penalty * ped_conflict
                  - p.stop_penalty * (needless or inside))
        self._d, self._v, self._t, self._prev = d2, v2, self._t + 1, a
        info = {"ran_red": ran_red, "ped_conflict": ped_conflict, "needless_stop": needless}
        return self.sim_observation(), float(reward), False, self._t >= self.horizon, info

    def get_sim_state(self) -> np.ndarray:
        return np.array([self._d, self._v, self._t, self._prev, self._ty, self._lag], dtype=np.float64)

    def set_sim_state(self, state: np.ndarray) -> None:
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (6,):
            raise ValueError(f"yellow-light state is [d, v, t, prev, t_yellow, lag], got shape {s.shape}")
        self._d, self._v = float(s[0]), float(s[1])
        self._t, self._prev, self._ty, self._lag = (int(round(x)) for x in s[2:])


if "alice_il/YellowLight-v0" not in gym.registry:
    gym.register("alice_il/YellowLight-v0", entry_point="alice_il.envs.yellow_light:YellowLightEnv",
                 disable_env_checker=True)
