"""Vectorised roll-outs over a set of synchronous envs, one batched policy call per step.

Episode ``i`` of a roll-out always uses reset seed ``seed + i`` and its own noise stream, so the
trajectories do not depend on how many envs run in parallel.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from alice_il.envs import Space, get_state, make, set_state, space_of
from alice_il.envs.sim import observe
from alice_il.types import DataError, Policy, Trajectory, action_problem


@dataclass
class RandomPolicy:
    """Uniformly random actions (the 'random' baseline); seeded."""

    space: Space
    seed: int = 0
    history: int = 0
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def act(self, obs: np.ndarray, prev_actions: np.ndarray, t: np.ndarray) -> np.ndarray:
        return self.space.random_actions(self.rng, len(obs))


@dataclass(frozen=True)
class Noise:
    """Demonstrator noise: ε-random actions (discrete) or Gaussian σ·(high−low)/2 (continuous).

    The *executed* action is perturbed; the recorded label stays the policy's intended action.
    """

    eps: float = 0.0
    sigma: float = 0.0

    def apply(self, acts: np.ndarray, space: Space, rng: np.random.Generator) -> np.ndarray:
        if space.discrete:
            if self.eps <= 0:
                return acts
            flip = rng.random(len(acts)) < self.eps
            return np.where(flip, space.random_actions(rng, len(acts)), acts)
        if self.sigma <= 0:
            return acts
        assert space.low is not None and space.high is not None
        scale = (space.high - space.low) / 2
        noisy = acts + self.sigma * scale * rng.standard_normal(acts.shape)
        return np.clip(noisy, space.low, space.high).astype(np.float32)


_POOL: dict[str, list[Any]] = {}


def _envs(env_id: str, env_kwargs: dict[str, Any], n: int) -> list[Any]:
    """Reuse envs across roll-out calls (making one costs far more than an episode of a
    short task). Every episode starts with a seeded reset, so reuse does not change results."""
    key = repr((env_id, sorted(env_kwargs.items())))
    pool = _POOL.setdefault(key, [])
    while len(pool) < n:
        pool.append(make(env_id, **env_kwargs))
    return pool[:n]


#: Wrappers whose ``step`` only checks and counts: a roll-out steps the bare env under them
#: itself (the wrappers' calls cost as much as a classic env's physics) and applies
#: ``TimeLimit``'s truncation from its own step counter.
_PASS_THROUGH = (gym.wrappers.TimeLimit, gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker)


def _fast_step(env: Any) -> tuple[Callable[[Any], tuple], int]:
    """``(step, limit)``: the bare env's ``step`` and the ``TimeLimit`` horizon (0: none) when
    every wrapper around the env is one of ``_PASS_THROUGH`` (the stack ``gymnasium.make``
    builds) and the passive checker has checked its first step; else ``(env.step, 0)``.
    The results are the wrapped env's, bit for bit: ``OrderEnforcing`` only refuses a step
    before a reset (a roll-out resets first) and ``TimeLimit`` truncates at ``limit``."""
    e, limit = env, 0
    while isinstance(e, gym.Wrapper):
        if type(e) not in _PASS_THROUGH or (type(e) is gym.wrappers.PassiveEnvChecker and not e.checked_step):
            return env.step, 0
        if type(e) is gym.wrappers.TimeLimit:
            limit = int(e._max_episode_steps) if limit == 0 else min(limit, int(e._max_episode_steps))
        e = e.env
    return e.step, limit


def _step_envs(fns: list[Callable[[Any], tuple]], limits: list[int], rows: list[int], actions: list[Any],
               elapsed: list[int]) -> tuple[list[Any], list[Any], list[tuple[int, bool, bool]]]:
    """Step each env once: ``fns[i](actions[i])``. Returns the observations, the rewards and the
    (slot, terminated, truncated) of the episodes that end; ``limits[i] > 0`` truncates at
    ``elapsed[i]`` (the env's step count after this step) ``>= limits[i]``, as ``TimeLimit``."""
    outs = [fn(a) for fn, a in zip(fns, actions)]
    ended = [(j, bool(o[2]), bool(o[3]) or 0 < lim <= t) for j, o, lim, t in zip(rows, outs, limits, elapsed)
             if o[2] or o[3] or 0 < lim <= t]
    return [o[0] for o in outs], [o[1] for o in outs], ended


StartFn = Callable[[int], tuple[np.ndarray, int] | tuple[np.ndarray, int, np.ndarray] | None]


def rollout(
    env_id: str,
    policy: Policy,
    n_episodes: int,
    *,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    labeler: Any = None,
    noise: Noise | None = None,
    record_states: bool = False,
    n_envs: int = 32,
    start: StartFn | None = None,
    max_steps: int | None = None,
    progress: bool = False,
    desc: str = "rollout",
) -> list[Trajectory]:
    """Run ``policy`` for ``n_episodes`` episodes and return them in episode order.

    ``labeler`` (anything with ``label(obs)``, e.g. an expert) labels every visited state; without
    it the label is the policy's own (pre-noise) action. ``start(i)`` may return a simulator
    state and time step to start episode ``i`` from (after the seeded reset), optionally with the
    (history, *A) previous actions to resume with (most recent first); ``max_steps``
    truncates episodes early (roll-in to a time step).
    """
    env_kwargs = dict(env_kwargs or {})
    n_envs = max(1, min(n_envs, n_episodes))
    envs = _envs(env_id, env_kwargs, n_envs)
    space = space_of(envs[0])
    k = policy.history
    act_dtype = np.int64 if space.discrete else np.float32
    done_trajs: dict[int, Trajectory] = {}
    # Per-slot buffers (slot = env), written for all active slots at once each step; an
    # episode's rows are copied out when it ends. Capacity grows if an episode outlasts it.
    spec = getattr(envs[0], "spec", None)
    cap = max(1, min(int(max_steps or 10**9), int(getattr(spec, "max_episode_steps", None) or 1000)))
    buf_obs = np.zeros((n_envs, cap) + space.obs_shape, dtype=np.float32)
    buf_act = np.zeros((n_envs, cap) + space.act_shape, dtype=act_dtype)
    buf_lab = np.zeros_like(buf_act)
    buf_rew = np.zeros((n_envs, cap), dtype=np.float64)
    length = np.zeros(n_envs, dtype=np.int64)
    episode = np.full(n_envs, -1, dtype=np.int64)
    rngs: list[np.random.Generator | None] = [None] * n_envs
    states: list[list[np.ndarray] | None] = [None] * n_envs
    fns: list[Callable[[Any], tuple]] = [e.step for e in envs]  # how each env steps, and its TimeLimit horizon
    limits = [0] * n_envs
    next_ep = 0
    cur_obs = np.zeros((n_envs,) + space.obs_shape, dtype=np.float32)
    cur_t = np.zeros(n_envs, dtype=np.int64)
    cur_prev = np.zeros((n_envs, k) + space.act_shape, dtype=act_dtype)

    def start_episode(j: int) -> None:
        nonlocal next_ep
        i = next_ep
        next_ep += 1
        env = envs[j]
        obs, _ = env.reset(seed=seed + i)
        t0 = 0
        prev = np.zeros((k,) + space.act_shape, dtype=act_dtype)
        if start is not None:
            s = start(i)
            if s is not None:
                set_state(env, s[0], s[1])
                obs, t0 = observe(env), int(s[1])
                if len(s) > 2 and k:
                    prev = np.asarray(s[2], dtype=act_dtype)[:k].reshape(prev.shape)  # type: ignore[misc]
        cur_obs[j] = obs
        cur_t[j] = t0
        if k:
            cur_prev[j] = prev
        episode[j], length[j] = i, 0
        fns[j], limits[j] = _fast_step(env)
        rngs[j] = np.random.default_rng([seed, i, 7]) if noise is not None else None
        states[j] = [get_state(env)] if record_states else None

    def finish(j: int, term: bool, trunc: bool) -> None:
        n = int(length[j])
        st = states[j]
        done_trajs[int(episode[j])] = Trajectory(
            obs=np.concatenate([buf_obs[j, :n], cur_obs[j][None]]),
            acts=buf_act[j, :n].copy(),
            labels=buf_lab[j, :n].copy(),
            rews=buf_rew[j, :n].astype(np.float32),
            terminated=term,
            truncated=trunc and not term,
            states=np.stack(st) if st is not None else None,
        )
        episode[j] = -1

    for j in range(n_envs):
        start_episode(j)
    active = np.arange(n_envs)
    bar = tqdm(total=n_episodes, desc=desc, disable=None if progress else True, leave=False)
    while len(done_trajs) < n_episodes:
        if int(length[active].max()) >= cap:  # grow every buffer along time
            bufs: list[np.ndarray] = [buf_obs, buf_act, buf_lab, buf_rew]
            buf_obs, buf_act, buf_lab, buf_rew = (
                np.concatenate([x, np.zeros((n_envs, cap) + x.shape[2:], dtype=x.dtype)], axis=1) for x in bufs
            )
            cap *= 2
        obs = cur_obs[active]
        raw = np.asarray(policy.act(obs, cur_prev[active], cur_t[active]))
        bad = action_problem(raw, len(obs), space)
        if bad:
            raise DataError(f"policy {type(policy).__name__} returned actions with {bad} on {env_id}; it must return valid actions")
        intended = raw.reshape((len(obs), *space.act_shape)).astype(act_dtype, copy=False)
        labels = np.asarray(labeler.label(obs)).astype(act_dtype, copy=False) if labeler is not None else intended
        executed = intended
        if noise is not None:
            executed = np.concatenate([noise.apply(intended[r : r + 1], space, rngs[j]) for r, j in enumerate(active)])  # type: ignore[arg-type]
        t_idx = length[active]
        buf_obs[active, t_idx] = obs
        buf_act[active, t_idx] = executed
        buf_lab[active, t_idx] = labels
        env_actions = executed.tolist() if space.discrete else list(executed)
        rows = active.tolist()
        next_obs, step_rews, ended = _step_envs([fns[j] for j in rows], [limits[j] for j in rows], rows, env_actions,
                                                (cur_t[active] + 1).tolist())
        if record_states:
            for j in rows:
                states[j].append(get_state(envs[j]))  # type: ignore[union-attr]
        cur_obs[active] = np.asarray(next_obs)
        buf_rew[active, t_idx] = step_rews
        length[active] += 1
        cur_t[active] += 1
        if k:
            cur_prev[active, 1:] = cur_prev[active, :-1]
            cur_prev[active, 0] = executed
        if max_steps is not None:
            done_now = {e[0] for e in ended}
            ended += [(j, False, True) for j in active.tolist() if length[j] >= max_steps and j not in done_now]
        for j, term, trunc in ended:
            finish(j, term, trunc)
            bar.update(1)
            if next_ep < n_episodes:
                start_episode(j)
        if ended:
            active = np.flatnonzero(episode >= 0)
    bar.close()
    return [done_trajs[i] for i in range(n_episodes)]


def returns(trajs: Sequence[Trajectory]) -> np.ndarray:
    return np.array([tr.ret for tr in trajs], dtype=np.float64)
