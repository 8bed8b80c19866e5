"""The algorithm contract: what an algorithm gets, what it returns, and how it registers.

An algorithm is one file: a config dataclass and one train function, registered together::

    @dataclass(frozen=True)
    class MyConfig:
        rounds: int = 3
        \"\"\"How many rounds.\"\"\"

    @algorithm("my-algo", config=MyConfig, needs={"demos"})
    def train(task: TrainInputs, cfg: MyConfig) -> TrainResult:
        ...

* ``TrainInputs`` carries the task (env id and knobs, spaces, whether the env has a simulator
  state), the learner settings of the run (``task.bc``: learner class, optimisation, validation
  split) and one ``Member`` per seed — its seed, its demonstrations and, only for algorithms that
  declare ``"expert"`` in ``needs``, the expert wrapped in a ``CountingExpert`` that counts every
  labelled state itself (a plug-in cannot under-report its queries). From Python,
  ``TrainInputs.from_demos`` builds one, and every algorithm is called ``train(task, cfg)``.
* ``TrainResult`` holds one ``Trained`` per member (its policy and extra row fields) and the
  metric ``history`` rows (each with ``"seed"`` and a step-like key such as ``"step"``,
  ``"round"`` or ``"iteration"``); the runner writes the history once, for every algorithm
  (CSV and TensorBoard under the run's log folder).
* ``needs`` ⊆ ``NEEDS``: ``demos`` (cached demonstrations), ``sim_state`` (resetting the simulator
  to a recorded state: the runner refuses an env without one up front), ``expert`` (online
  expert queries; counted). Every algorithm may roll out in the env (``alice_il.data.rollout``).
  A spec can refine its needs from the config (``needs_for``), e.g. ALICE-Cov needs a simulator
  state only with ``ratio_on = "state"``.
* ``batched=False`` declares that the members train one after another (``member_by_member``),
  not as one batch: ``bench`` then runs each seed of such a cell as its own job by default, so a
  cell's seeds train in parallel (``--seeds-per-job`` overrides it).

The registry (``REGISTRY``, in registration order) is the one list of algorithms: the CLI's
choices, the report's order, the runner's checks, ``alice-il algos``, the docs' generated tables
and the contract tests (with each spec's ``smoke_params``) all read it: a built-in algorithm is its
module and its lines in ``ALGORITHMS`` (``algorithms/builtin.py``). An algorithm outside the package plugs in by import path
(``--algo pkg.module:attr``, where ``attr`` is the decorated function), without registering
globally (``resolve``).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from alice_il.algorithms.builtin import ALGORITHMS, BUILTIN
from alice_il.algorithms.counting import CountingExpert as CountingExpert  # re-exported: part of the contract
from alice_il.algorithms.listing import _default_needs, describe, field_docs  # noqa: F401 (specs as text)
from alice_il.envs import Space
from alice_il.types import ConfigError, Policy, Trajectory
from alice_il.utils import describe_exception

if TYPE_CHECKING:
    from alice_il.algorithms.bc import BCConfig

NEEDS = frozenset({"demos", "sim_state", "expert"})
#: The parts an algorithm can play in a report (``Spec.role``); "" is a contender.
ROLES = ("", "baseline", "reference", "ceiling", "floor")


@dataclass(frozen=True)
class Member:
    """One seed of a batched training run."""

    seed: int
    demos: list[Trajectory]
    expert: CountingExpert | None = None


@dataclass(frozen=True)
class TrainInputs:
    """Everything an algorithm gets (see the module docstring)."""

    env_id: str
    env_kwargs: dict[str, Any]
    space: Space
    members: tuple[Member, ...]
    bc: BCConfig
    sim_state: bool = False
    """Whether the env can be reset to a recorded simulator state (``alice_il.envs.set_state``)."""
    progress: bool = False

    @classmethod
    def from_demos(cls, demos: Sequence[Sequence[Trajectory]], env_id: str, *, bc: BCConfig | None = None,
                   seeds: Iterable[int] | None = None, expert: Any = None, env_kwargs: dict[str, Any] | None = None,
                   progress: bool = False) -> TrainInputs:
        """The inputs of a run from Python: ``demos[i]`` are the demonstrations of seed ``seeds[i]``
        (default 0, 1, …) on ``env_id`` (made with ``env_kwargs``; its space and simulator state are
        read from it), the learner settings ``bc`` (default ``BCConfig()``) and the ``expert`` that
        algorithms needing one query, in one ``CountingExpert`` per member (as the runner does)."""
        from alice_il.algorithms.bc import BCConfig
        from alice_il.envs import make, space_of, supports_state
        from alice_il.types import check_trajectories

        seed_list = [int(s) for s in (range(len(demos)) if seeds is None else seeds)]
        if len(seed_list) != len(demos):
            raise ConfigError(f"from_demos: got {len(demos)} demonstration sets for {len(seed_list)} seeds; give one per seed")
        env = make(env_id, **(env_kwargs or {}))
        try:
            space, sim_state = space_of(env), supports_state(env)
        finally:
            env.close()
        if any(demos):  # an algorithm without "demos" in its needs may get none
            check_trajectories([tr for trajs in demos for tr in trajs], space)
        if expert is not None and (expert.space.discrete, expert.space.n_actions) != (space.discrete, space.n_actions):
            raise ConfigError(f"from_demos: the expert acts in {expert.space} but {env_id} needs {space}")
        members = tuple(Member(s, list(d), None if expert is None else CountingExpert(expert)) for s, d in zip(seed_list, demos))
        return cls(env_id, dict(env_kwargs or {}), space, members, bc or BCConfig(), sim_state, progress)

    @property
    def seeds(self) -> list[int]:
        return [m.seed for m in self.members]

    @property
    def demos(self) -> list[list[Trajectory]]:
        return [m.demos for m in self.members]


@dataclass
class Trained:
    """One member's outcome: its policy, extra fields for its results row, and other policies the
    runner should evaluate on the same episodes (e.g. ``{"init": bc_start}`` adds ``init_return``
    and ``init_mismatch`` to the row: a paired baseline inside the row)."""

    policy: Policy
    info: dict[str, Any] = field(default_factory=dict)
    also_evaluate: dict[str, Policy] = field(default_factory=dict)


@dataclass
class TrainResult:
    members: list[Trained]
    history: list[dict[str, Any]] = field(default_factory=list)

    @property
    def policies(self) -> list[Policy]:
        return [m.policy for m in self.members]


Train = Callable[[TrainInputs, Any], TrainResult]


def member_by_member(task: TrainInputs, train_member: Callable[[Member], tuple[Trained, list[dict[str, Any]]]]) -> TrainResult:
    """Train the members one after another (an algorithm whose seeds cannot share a batch; each
    member seeded from its own streams, so its row does not depend on the others). An algorithm
    that calls it registers with ``batched=False``, so ``bench`` runs its seeds as parallel jobs."""
    out, history = [], []
    for member in task.members:
        trained, rows = train_member(member)
        out.append(trained)
        history += rows
    return TrainResult(out, history)


@dataclass(frozen=True)
class NoConfig:
    """No settings (an algorithm whose only settings are the run's learner fields)."""


@dataclass(frozen=True)
class Spec:
    """A registered algorithm: name, config class, needs and train function."""

    name: str
    config: type
    needs: frozenset[str]
    train: Train
    doc: str = ""
    needs_for: Callable[[Any], frozenset[str]] | None = None
    """Refines ``needs`` from a parsed config (e.g. a simulator state only for some settings)."""
    source: str = ""
    """``module:attr`` of the train function (plug-ins: what a row records)."""
    variants: dict[str, type] | None = None
    """Several config classes chosen by a ``variant`` param (the first is the default)."""
    no_state_hint: str = ""
    """What to use instead when the env has no simulator state (said in the refusal)."""
    val_fraction: float = 0.0
    """The run's default ``val_fraction`` for this algorithm: 0 (train on every demonstration) unless
    the algorithm selects by a held-out loss on demonstrations it must keep back."""
    smoke_params: dict[str, Any] | None = None
    """Params that make a run cheap but still exercise every part of the algorithm (the contract
    tests run every registered algorithm with them); required of a built-in algorithm."""
    min_demos: int = 1
    """The fewest demonstrations per seed a run needs (the contract tests use at least this many)."""
    report_sections: tuple[Callable[[Any], list[str]], ...] = ()
    """The algorithm's own report sections: each takes the report's ``Analysis`` and returns
    Markdown lines (empty when its rows carry nothing to show)."""
    role: str = ""
    """The part the algorithm plays in a report (``ROLES``): ``baseline`` (what every contender is
    compared with, paired on seeds, and gap closed's 0: BC), ``reference`` (gap closed's 1:
    DAgger, unless a configuration is marked ``reference = true``), ``ceiling`` / ``floor`` (the
    normalisation anchors, score 1 and 0: the expert and random; not contenders), or "" (a contender)."""
    batched: bool = True
    """Whether the members train as one batch (False: one after another, ``member_by_member``;
    ``bench`` then makes one job per seed of its cells unless ``--seeds-per-job`` says otherwise)."""

    def __call__(self, task: TrainInputs, cfg: Any) -> TrainResult:
        """Train on ``task`` with ``cfg`` (its ``bc`` field, if any, set to ``task.bc``, as ``parse``
        sets the run's); a task without what ``cfg`` needs (a simulator state, every member's
        expert) is refused before any work."""
        if _has_bc(cfg) and cfg.bc != task.bc:
            cfg = dataclasses.replace(cfg, bc=task.bc)
        needs = self.needs_of(cfg)
        if "sim_state" in needs and not task.sim_state:
            hint = f"; {self.no_state_hint}" if self.no_state_hint else ""
            raise ConfigError(f"{self.name} with these params needs a simulator state, which {task.env_id} does not "
                              f"offer (define get_sim_state()/set_sim_state() on the env){hint}")
        if "expert" in needs and any(m.expert is None for m in task.members):
            raise ConfigError(f"{self.name} needs the expert, but the task's members have none; pass expert= to "
                              "TrainInputs.from_demos")
        return self.train(task, cfg)

    def needs_of(self, cfg: Any) -> frozenset[str]:
        return self.needs_for(cfg) if self.needs_for is not None else self.needs

    def parse(self, params: dict[str, Any], bc: BCConfig, where: str = "params") -> Any:
        """``params`` parsed strictly into the config (unknown keys name the nearest one), with
        the run's learner settings injected into a ``bc`` field if the config has one, and the
        config's own ``check()`` run."""
        from alice_il.parse import from_dict

        params = dict(params)
        if "bc" in params:
            raise ConfigError(f"{where}: the learner and optimisation settings come from the run config, not params.bc")
        cls = self.config
        if self.variants:
            variant = params.pop("variant", next(iter(self.variants)))
            if variant not in self.variants:
                raise ConfigError(f"{where}.variant must be one of {list(self.variants)}, got {variant!r}")
            cls, where = self.variants[variant], f"{where} ({self.name} {variant})"
        if params and not dataclasses.fields(cls):
            raise ConfigError(f"{self.name} takes no params, got {sorted(params)}; its settings are run fields "
                              "(lr, steps, batch_size, weight_decay, val_fraction, hidden, history, hide)")
        try:
            cfg = from_dict(cls, params, where=where)
            if _has_bc(cfg):
                cfg = dataclasses.replace(cfg, bc=bc)
        except ConfigError:
            raise
        except (Exception, SystemExit) as e:  # the config class's own code (__post_init__) failed
            raise ConfigError(f"{where}: building {cls.__name__} failed: {describe_exception(e)}") from e
        check = getattr(cfg, "check", None)
        if check is not None:
            try:
                check()
            except ValueError as e:
                raise ConfigError(f"{where}: {e}") from e
            except (Exception, SystemExit) as e:  # a check() that fails instead of refusing
                raise ConfigError(f"{where}: {cls.__name__}.check() failed: {describe_exception(e)}") from e
        return cfg


def _has_bc(cfg: Any) -> bool:
    """Whether a config has a ``bc`` field (the run's learner settings go there)."""
    return dataclasses.is_dataclass(cfg) and any(f.name == "bc" for f in dataclasses.fields(cfg))


REGISTRY: dict[str, Spec] = {}


def algorithm(name: str, *, config: type, needs: Sequence[str] | set[str] = ("demos",),
              needs_for: Callable[[Any], frozenset[str]] | None = None, variants: dict[str, type] | None = None,
              no_state_hint: str = "", val_fraction: float = 0.0, smoke_params: dict[str, Any] | None = None,
              min_demos: int = 1, report_sections: Sequence[Callable[[Any], list[str]]] = (), role: str = "",
              batched: bool = True, register: bool = True) -> Callable[[Train], Spec]:
    """Register ``train`` under ``name`` with its config class and needs (see the module docstring).

    ``smoke_params`` (required of a built-in) are cheap params the contract tests run it with,
    ``min_demos`` the fewest demonstrations a run needs, ``report_sections`` the algorithm's own
    report sections (``Spec.report_sections``), ``role`` its part in a report (``Spec.role``),
    ``batched=False`` that its members train one after another (``Spec.batched``). ``register=False`` builds the spec without adding
    it to ``REGISTRY`` (plug-ins loaded by import path need not register)."""
    bad = set(needs) - NEEDS
    if bad:
        raise ValueError(f"unknown needs {sorted(bad)}; choose from {sorted(NEEDS)}")
    if not dataclasses.is_dataclass(config):
        raise TypeError(f"config of {name!r} must be a dataclass, got {config!r}")
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; choose from {list(ROLES)}")

    def deco(train: Train) -> Spec:
        spec = Spec(name, config, frozenset(needs), train, inspect.getdoc(train) or "", needs_for,
                    f"{train.__module__}:{train.__qualname__}", variants, no_state_hint, val_fraction,
                    smoke_params, min_demos, tuple(report_sections), role, batched)
        if register and _is_ours(train):
            if name in REGISTRY and REGISTRY[name].source != spec.source:
                raise ValueError(f"algorithm {name!r} is registered twice ({REGISTRY[name].source}, {spec.source})")
            REGISTRY[name] = spec
        return spec

    return deco


def _is_ours(fn: Callable[..., Any]) -> bool:
    return fn.__module__.startswith("alice_il.")


@functools.cache
def load_builtin() -> None:
    """Import the package's algorithm modules (each registers itself), once."""
    for mod in BUILTIN:
        importlib.import_module(mod)


def check_name(name: str) -> None:
    """Refuse an algorithm name that is neither registered, nor built in (``ALGORITHMS``), nor a
    plug-in's ``module:attr``; imports no algorithm module (no torch)."""
    if name in REGISTRY or name in ALGORITHMS or ":" in name:
        return
    import difflib

    names = list(dict.fromkeys([*ALGORITHMS, *REGISTRY]))
    near = difflib.get_close_matches(name, names, n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise ConfigError(f"algo {name!r} is unknown{hint}; choose one of {', '.join(names)} or give a plug-in as "
                      "'package.module:attr'")


def resolve(name: str) -> Spec:
    """A registered algorithm by name, or a plug-in by ``module:attr`` (the decorated function).
    A built-in name imports only its own module (``ALGORITHMS``), which imports no torch: an
    algorithm's torch machinery is imported when it trains."""
    check_name(name)
    if name in ALGORITHMS:
        importlib.import_module(ALGORITHMS[name])
    if name in REGISTRY:
        return REGISTRY[name]
    load_builtin()
    module, attr = name.split(":", 1)
    fix = "check the module path (PYTHONPATH) and name"
    try:
        obj: Any = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name and (module + ".").startswith(e.name + "."):  # the module (or its package) is not there
            raise ConfigError(f"algo {name!r}: cannot import the plug-in ({e}); {fix}") from e
        raise ConfigError(f"algo {name!r}: importing the plug-in failed: {describe_exception(e)}") from e
    except (Exception, SystemExit) as e:  # the plug-in's own code failed while importing
        raise ConfigError(f"algo {name!r}: importing the plug-in failed: {describe_exception(e)}") from e
    try:
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError as e:
        raise ConfigError(f"algo {name!r}: cannot import the plug-in ({e}); {fix}") from e
    if not isinstance(obj, Spec):
        raise ConfigError(f"algo {name!r} is a {type(obj).__name__}, not an algorithm: decorate its train function "
                          "with @alice_il.algorithms.api.algorithm(name, config=..., needs=...)")
    return obj


def order(name: str) -> int:
    """Position of an algorithm in reports: its module's place in ``BUILTIN``, then registration
    order within the module (so import order elsewhere cannot reorder a report); plug-ins last."""
    load_builtin()
    if name not in REGISTRY:
        return len(BUILTIN) * 1000
    module = REGISTRY[name].source.split(":")[0]
    rank = next((i for i, m in enumerate(BUILTIN) if module == m or module.startswith(m + ".")), len(BUILTIN))
    return rank * 1000 + list(REGISTRY).index(name)
