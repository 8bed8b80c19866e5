"""The object API, beside the functional one: ``make_algorithm(name, env, ...).fit(demos)`` returns
a policy with ``predict(obs)``, ``evaluate(policy, env)`` scores it and ``collect_demos(env,
expert, n)`` records an expert, in the conventions of Gymnasium (env objects), Stable-Baselines3
(``predict``, ``evaluate_policy``) and imitation (an algorithm object that trains)::

    import alice_il
    from alice_il.experts import load_expert

    env = gymnasium.wrappers.TimeLimit(gymnasium.make("CartPole-v1").unwrapped, 300)
    expert = load_expert(None, "CartPole-v1")
    demos = alice_il.collect_demos(env, expert, 10)
    policy = alice_il.make_algorithm("dagger", env, expert=expert, rounds=2).fit(demos)
    action, _ = policy.predict(obs)
    mean, std = alice_il.evaluate(policy, env, n_episodes=10)

``env`` is a Gymnasium id, a ``gymnasium.Env`` instance (wrappers included) or a function that
makes one. An instance is never stepped itself: it is copied (``copy.deepcopy``) once and
registered under a private Gymnasium id whose every ``make`` returns a fresh copy of that
snapshot, so the algorithms, which make their envs by id, run on it unchanged (seeded resets,
batched roll-outs). Underneath is the functional API (``TrainInputs.from_demos`` and
``train(task, cfg)``), so several seeds still train as one batched model (``seeds=``).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvCreator

from alice_il.algorithms.api import Spec, TrainResult, resolve
from alice_il.algorithms.bc import BCConfig
from alice_il.envs import Space, check_env_id, has_time_limit, make, space_of, supports_state
from alice_il.metrics import EvalResult
from alice_il.types import ConfigError, Policy, Trajectory, check_range

__all__ = ["Algorithm", "Evaluation", "FittedPolicy", "collect_demos", "env_id_of", "evaluate", "make_algorithm"]

#: The learner settings ``learner=`` takes as a dict (the run fields of ``alice-il run``).
LEARNER_FIELDS = ("hidden", "head", "history", "hide", "lr", "steps", "batch_size", "weight_decay", "val_fraction",
                  "standardize", "checkpoint")
#: Wrappers that leave observations as the simulator state gives them (``envs.observe``).
_STATE_SAFE = (gym.wrappers.TimeLimit, gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker,
               gym.wrappers.RecordEpisodeStatistics, gym.RewardWrapper, gym.ActionWrapper)
_IDS: dict[int, tuple[Any, str]] = {}  # id(instance or factory) -> (it, its private Gymnasium id)


def env_id_of(env: Any) -> str:
    """The Gymnasium id alice-il makes ``env`` by: the id itself, or a private id registered for
    an instance (made as deep copies of a snapshot taken now) or a factory (called per make)."""
    if isinstance(env, str):
        check_env_id(env)
        return env
    if id(env) in _IDS and _IDS[id(env)][0] is env:
        return _IDS[id(env)][1]
    if isinstance(env, gym.Env):
        try:
            snapshot = copy.deepcopy(env)
        except Exception as e:  # the env's own state (a renderer, a socket) cannot be copied
            raise ConfigError(f"env: cannot copy the {type(env).__name__} instance ({type(e).__name__}: {e}); alice-il "
                              "steps copies of it, so pass a function that makes the env instead "
                              "(env=lambda: MyWrapper(gymnasium.make(...)))") from e
        name, entry = type(env.unwrapped).__name__, _copier(snapshot)
    elif callable(env):
        name, entry = "factory", _checked_factory(env)
    else:
        raise ConfigError(f"env must be a Gymnasium env id, a gymnasium.Env instance or a function returning one, got "
                          f"{type(env).__name__} {env!r:.80}")
    env_id = f"alice-il-instance/{name}-{uuid.uuid4().hex[:8]}-v0"
    gym.register(env_id, entry_point=entry, disable_env_checker=True, order_enforce=False)
    _IDS[id(env)] = (env, env_id)
    return env_id


def _copier(snapshot: gym.Env) -> EnvCreator:
    def entry(**kwargs: Any) -> gym.Env:  # make passes no keywords (an instance has its own)
        return copy.deepcopy(snapshot)
    return entry


def _checked_factory(factory: Callable[[], Any]) -> EnvCreator:
    def entry(**kwargs: Any) -> gym.Env:
        env = factory(**kwargs)
        if not isinstance(env, gym.Env):
            raise TypeError(f"the env function returned {type(env).__name__}, not a gymnasium.Env")
        return env
    return entry


@dataclass(frozen=True)
class _EnvFacts:
    space: Space
    sim_state: bool
    state_refusal: str  # why a simulator state cannot be used here ("" when it can)


def _env_facts(env_id: str, what: str) -> _EnvFacts:
    """Make the env once: its spaces, whether a simulator state gives its observations, and that
    its episodes end (refused before any work otherwise)."""
    env = make(env_id)
    try:
        if not has_time_limit(env):
            raise ConfigError(f"{what}: the env's episodes never end by themselves (no time limit); wrap it: "
                              "gymnasium.wrappers.TimeLimit(env, max_episode_steps=...)")
        unsafe = [type(w).__name__ for w in _wrappers(env) if not isinstance(w, _STATE_SAFE)]
        refusal = "" if supports_state(env) else "the env offers no simulator state (define get_sim_state()/set_sim_state())"
        if not refusal and unsafe:
            refusal = (f"its wrapper {unsafe[0]} may change observations, which a restored simulator state would not "
                       "show; put the change inside the env class, or use an algorithm without sim_state")
        return _EnvFacts(space_of(env), not refusal, refusal)
    finally:
        env.close()


def _wrappers(env: gym.Env) -> list[gym.Wrapper]:
    out: list[gym.Wrapper] = []
    e: Any = env
    while isinstance(e, gym.Wrapper):
        out.append(e)
        e = e.env
    return out


class _Predictor:
    """An SB3-like model (``predict(obs, deterministic=True) -> (action, state)``) as a ``Policy``."""

    history = 0

    def __init__(self, model: Any) -> None:
        self.model = model

    def act(self, obs: np.ndarray, prev_actions: Any = None, t: Any = None) -> np.ndarray:
        out = self.model.predict(obs, deterministic=True)
        return np.asarray(out[0] if isinstance(out, tuple) else out)


class _PerObservation:
    """A function of one observation (``action = fn(obs)``, Gymnasium's loop) as a ``Policy``."""

    history = 0

    def __init__(self, fn: Callable[[np.ndarray], Any]) -> None:
        self.fn = fn

    def act(self, obs: np.ndarray, prev_actions: Any = None, t: Any = None) -> np.ndarray:
        return np.stack([np.asarray(self.fn(o)) for o in obs])


def as_policy(obj: Any, what: str = "policy") -> Policy:
    """``obj`` as a ``Policy``: one already (``act`` and ``history``), an SB3-like model (``predict``,
    given a batch), or a function of one observation."""
    if hasattr(obj, "act") and hasattr(obj, "history"):
        return obj  # type: ignore[no-any-return]
    if hasattr(obj, "predict"):
        return _Predictor(obj)
    if callable(obj):
        return _PerObservation(obj)
    raise ConfigError(f"{what} must be an alice-il policy, an object with predict(obs) (an SB3 model) or a function "
                      f"obs -> action, got {type(obj).__name__}")


@dataclass(frozen=True)
class _AsExpert:
    """A policy-like expert as a labelling oracle (``label(obs)``, what ``CountingExpert`` counts)."""

    policy: Policy
    space: Space
    history: int = 0
    id: str = "user"

    def label(self, obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        return np.asarray(self.policy.act(obs, np.zeros((n, 0) + self.space.act_shape), np.zeros(n, dtype=np.int64)))

    def act(self, obs: np.ndarray, prev_actions: Any = None, t: Any = None) -> np.ndarray:
        return self.label(obs)


def as_expert(obj: Any, space: Space) -> Any:
    """``obj`` as an expert: an alice-il ``Expert`` (``label`` and ``space``) as it is, anything
    ``as_policy`` takes as a labelling oracle (refused if it reads previous actions), None as None."""
    if obj is None or (hasattr(obj, "label") and hasattr(obj, "space")):
        return obj
    policy = as_policy(obj, "expert")
    if policy.history:
        raise ConfigError(f"expert reads {policy.history} previous actions; an expert labels a state from the "
                          "observation alone")
    return _AsExpert(policy, space)


@dataclass(frozen=True)
class FittedPolicy:
    """A trained policy with SB3's ``predict``; still a ``Policy`` (``act``, ``history``), so every
    function of the functional API takes it. ``policy`` is the algorithm's own policy object."""

    policy: Policy
    space: Space
    seed: int = 0

    @property
    def history(self) -> int:
        return int(self.policy.history)

    def act(self, obs: np.ndarray, prev_actions: np.ndarray, t: np.ndarray) -> np.ndarray:
        return self.policy.act(obs, prev_actions, t)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action for one observation (or a batch), as SB3's ``predict``: ``(action, state)``.

        ``state`` is None for a policy that reads only the observation; one that reads previous
        actions (BC+H) or the time step returns ``(prev_actions, t)``, to be passed back with the
        next observation (``episode_start`` true starts an episode), as SB3's recurrent policies do."""
        if not deterministic:
            raise ConfigError("predict(deterministic=False): alice-il policies act greedily (the argmax or the mean "
                              "action); use deterministic=True")
        x = np.asarray(obs, dtype=np.float32)
        single = x.shape == self.space.obs_shape
        if not single and x.shape[1:] != self.space.obs_shape:
            raise ConfigError(f"predict: obs has shape {x.shape}; this policy takes {self.space.obs_shape} or a batch "
                              f"(n, {', '.join(map(str, self.space.obs_shape))})")
        x = x[None] if single else x
        prev, t = self._state(len(x), state, episode_start)
        action = np.asarray(self.policy.act(x, prev, t))
        if self._stateless():
            return (action[0] if single else action), None
        k = self.history
        if k:
            prev = np.concatenate([action.reshape((len(x), 1) + self.space.act_shape).astype(prev.dtype), prev[:, :k - 1]], 1)
        return (action[0] if single else action), (prev, t + 1)

    def _stateless(self) -> bool:
        from alice_il.policies import LearnerPolicy

        return isinstance(self.policy, LearnerPolicy) and self.policy.history == 0

    def _state(self, n: int, state: Any, episode_start: Any) -> tuple[np.ndarray, np.ndarray]:
        dtype = np.int64 if self.space.discrete else np.float32
        prev = np.zeros((n, self.history) + self.space.act_shape, dtype=dtype)
        t = np.zeros(n, dtype=np.int64)
        if state is not None:
            prev, t = np.array(state[0], dtype=dtype).reshape(prev.shape), np.array(state[1], dtype=np.int64).reshape(n)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(-1)
            prev[start], t[start] = 0, 0
        return prev, t


@dataclass
class Algorithm:
    """An algorithm set up on an env (``make_algorithm``): ``fit(demos)`` trains every seed in
    ``seeds`` as one batched model and returns the first seed's policy; after it, ``policies`` (one
    per seed), ``result`` (the ``TrainResult``: row info, history) and ``queries`` (expert labels
    counted per seed)."""

    name: str
    spec: Spec
    config: Any
    env_id: str
    space: Space
    seeds: list[int]
    learner: BCConfig
    expert: Any = None
    result: TrainResult | None = None
    policies: list[FittedPolicy] = field(default_factory=list)
    queries: list[int] = field(default_factory=list)

    @property
    def policy(self) -> FittedPolicy:
        if not self.policies:
            raise ConfigError(f"{self.name} has no policy yet: call fit(demos) first")
        return self.policies[0]

    def fit(self, demos: Any) -> FittedPolicy:
        """Train on ``demos``: a list of ``Trajectory`` (every seed's), one such list per seed, or
        the path of a demonstration file; returns the first seed's policy."""
        from alice_il.algorithms.api import TrainInputs
        from alice_il.experiments.config import RunConfig
        from alice_il.experiments.runner import check_result

        sets = self._demo_sets(demos)
        task = TrainInputs.from_demos(sets, self.env_id, bc=self.learner, seeds=self.seeds, expert=self.expert)
        result = self.spec(task, self.config)
        check_result(result, RunConfig(env=self.env_id, algo=self.name), self.seeds)
        self.result = result
        self.policies = [FittedPolicy(t.policy, self.space, s) for t, s in zip(result.members, self.seeds)]
        self.queries = [m.expert.queries if m.expert is not None else 0 for m in task.members]
        return self.policies[0]

    def _demo_sets(self, demos: Any) -> list[list[Trajectory]]:
        from alice_il.data import load_demos

        if isinstance(demos, str | os.PathLike):
            demos = load_demos(os.fspath(demos), self.space)[0]
        if not isinstance(demos, Sequence) or isinstance(demos, str):
            raise ConfigError(f"fit: demos must be a list of Trajectory, one such list per seed or a demonstration "
                              f"file's path, got {type(demos).__name__}")
        per_seed = bool(demos) and all(isinstance(d, Sequence) for d in demos)
        if per_seed and len(demos) != len(self.seeds):
            raise ConfigError(f"fit: got {len(demos)} demonstration sets for seeds {self.seeds}; give one per seed, or "
                              "one list of trajectories for all of them")
        sets = [list(d) for d in demos] if per_seed else [list(demos)] * len(self.seeds)
        needs = self.spec.needs_of(self.config)
        if "demos" in needs and min(len(s) for s in sets) < self.spec.min_demos:
            raise ConfigError(f"fit: {self.name} trains on at least {self.spec.min_demos} demonstration(s) per seed, got "
                              f"{min(len(s) for s in sets)}; collect them: alice_il.collect_demos(env, expert, n)")
        if "sim_state" in needs and any(tr.states is None for s in sets for tr in s):
            raise ConfigError(f"fit: {self.name} needs the demonstrations' simulator states, and some have none; "
                              "alice_il.collect_demos records them on an env with a simulator state")
        return sets


def make_algorithm(name: str, env: Any, *, expert: Any = None, seed: int = 0, seeds: Sequence[int] | None = None,
                   learner: BCConfig | dict[str, Any] | None = None, **params: Any) -> Algorithm:
    """Algorithm ``name`` (registered, or a plug-in's ``module:attr``) on ``env`` (an id, a
    ``gymnasium.Env`` instance or a function making one), its ``params`` parsed strictly into its
    config (``alice-il algos NAME`` lists them), ``learner`` the learner settings (a ``BCConfig``,
    or a dict of the run fields: ``LEARNER_FIELDS``, e.g. ``{"steps": 2_000}``; default: those of
    ``alice-il run``), ``expert`` what the algorithms that query one label with (an ``Expert``, an
    SB3-like model or a function obs -> action). Every setting is checked here, before any work."""
    spec = resolve(name)
    seed_list = _seeds(seed, seeds)
    bc = _learner(name, learner)
    env_id = env_id_of(env)
    facts = _env_facts(env_id, f"make_algorithm({name!r})")
    from alice_il.experiments.validate import check_learner

    check_learner(bc.policy.hide, bc.policy.hidden, bc.policy.history, bc.policy.head, facts.space, "learner")
    cfg = spec.parse(_params(spec, params), bc, where=f"params ({name})")
    needs = spec.needs_of(cfg)
    if "expert" in needs and expert is None:
        raise ConfigError(f"{name} queries the expert: pass expert= (an alice-il Expert, e.g. "
                          "alice_il.experts.load_expert(None, 'CartPole-v1'), an SB3 model or a function obs -> action)")
    if "sim_state" in needs and not facts.sim_state:
        hint = f"; {spec.no_state_hint}" if spec.no_state_hint else ""
        raise ConfigError(f"{name} with these params resets the simulator to recorded states, but {facts.state_refusal}"
                          f"{hint}")
    labeler = as_expert(expert, facts.space)
    return Algorithm(name, spec, cfg, env_id, facts.space, seed_list, bc, labeler)


def _seeds(seed: int, seeds: Sequence[int] | None) -> list[int]:
    from alice_il.experiments.config import SEED_LIMIT

    if seeds is not None and seed != 0:
        raise ConfigError(f"give seed or seeds, not both (got seed={seed!r} and seeds={list(seeds)!r})")
    out = [seed] if seeds is None else list(seeds)
    if not out or len(set(out)) != len(out):
        raise ConfigError(f"seeds must be distinct integers, at least one, got {out!r}")
    for s in out:
        check_range("seed", s, 0, SEED_LIMIT, integer=True, hi_open=True)
    return [int(s) for s in out]


def _learner(name: str, learner: BCConfig | dict[str, Any] | None) -> BCConfig:
    """The learner settings: a ``BCConfig`` as given, or the run's (``runner.bc_config``: bc-h's
    history of 1, the algorithm's default ``val_fraction``) with a dict's fields over them."""
    from alice_il.experiments.config import RunConfig
    from alice_il.experiments.runner import bc_config
    from alice_il.parse import from_dict

    if isinstance(learner, BCConfig):
        return learner
    if learner is not None and not isinstance(learner, dict):
        raise ConfigError(f"learner must be a BCConfig or a dict of {', '.join(LEARNER_FIELDS)}, got "
                          f"{type(learner).__name__}")
    given = dict(learner or {})
    for k in given:
        if k not in LEARNER_FIELDS:
            near = difflib.get_close_matches(str(k), LEARNER_FIELDS, n=1)
            hint = f"did you mean {near[0]!r}?" if near else f"valid keys: {', '.join(LEARNER_FIELDS)}"
            raise ConfigError(f"unknown key {k!r} in learner ({hint}); the algorithm's own settings are params")
    return bc_config(from_dict(RunConfig, {**given, "algo": name}, where="learner"))


def _params(spec: Spec, params: dict[str, Any]) -> dict[str, Any]:
    """``params``, refusing a learner setting given as an algorithm param (with where it goes)."""
    configs = [spec.config, *(spec.variants or {}).values()]
    own = {f.name for c in configs for f in dataclasses.fields(c)} | ({"variant"} if spec.variants else set())
    for k, v in params.items():
        if k in LEARNER_FIELDS and k not in own:
            raise ConfigError(f"{k} is a learner setting, not a param of {spec.name}: pass learner={{{k!r}: {v!r}}}")
    return params


@dataclass(frozen=True)
class Evaluation(EvalResult):
    """``metrics.EvalResult`` that unpacks as ``mean, std`` of the return, as SB3's
    ``evaluate_policy`` returns them."""

    def __iter__(self) -> Iterator[float]:
        return iter((self.return_mean, self.return_std))


def evaluate(policy: Any, env: Any, n_episodes: int = 10, seed: int = 0, *, expert: Any = None) -> Evaluation:
    """Roll ``policy`` (an alice-il policy, an SB3-like model or a function obs -> action) out for
    ``n_episodes`` episodes on ``env`` (an id, an instance or a function making one; episode ``i``
    resets with seed ``seed + i``). Unpacks as ``mean, std`` of the return, like SB3's
    ``evaluate_policy``; ``.mismatch`` is the on-policy expert mismatch when ``expert`` is given."""
    from alice_il.metrics import evaluate as evaluate_on

    check_range("n_episodes", n_episodes, 1, None, integer=True)
    check_range("seed", seed, 0, None, integer=True)
    env_id = env_id_of(env)
    facts = _env_facts(env_id, "evaluate")
    if isinstance(policy, FittedPolicy) and _kind(policy.space) != _kind(facts.space):
        raise ConfigError(f"evaluate: the policy was fitted on observations {policy.space.obs_shape} and actions "
                          f"{_kind(policy.space)[1:]}, but the env has {facts.space.obs_shape} and "
                          f"{_kind(facts.space)[1:]}; evaluate it on an env like the one it was fitted on")
    res = evaluate_on(as_policy(policy), env_id, n_episodes=n_episodes, seed=seed, space=facts.space,
                      expert=as_expert(expert, facts.space))
    return Evaluation(**{f.name: getattr(res, f.name) for f in dataclasses.fields(res)})


def _kind(space: Space) -> tuple[Any, ...]:
    return space.obs_shape, "discrete" if space.discrete else "continuous", space.n_actions


def collect_demos(env: Any, expert: Any, n: int, *, seed: int = 0, noise: float = 0.0) -> list[Trajectory]:
    """``n`` trajectories of ``expert`` on ``env`` (episode ``i`` reset with seed ``seed + i``),
    with simulator states when the env offers them; ``noise`` perturbs the executed actions
    (ε-random for discrete actions, Gaussian σ in half-ranges for continuous), the labels stay the
    expert's. Cached under the data folder for an env id and an alice-il ``Expert``, as
    ``alice_il.data.collect_demos``."""
    from alice_il.data import Noise
    from alice_il.data import collect_demos as collect
    from alice_il.experts import Expert

    env_id = env_id_of(env)
    facts = _env_facts(env_id, "collect_demos")
    if expert is None:
        raise ConfigError("collect_demos: expert is None; pass the expert to record (an alice-il Expert, an SB3 model "
                          "or a function obs -> action)")
    labeler = as_expert(expert, facts.space)
    check_range("noise", noise, 0, 1)
    how = Noise(eps=noise) if facts.space.discrete else Noise(sigma=noise)
    return collect(env_id, labeler, n, seed=seed, noise=how, cache=isinstance(env, str) and isinstance(expert, Expert))
