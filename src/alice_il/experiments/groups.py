"""Results rows grouped into configurations, and how a configuration is named in a report.

* **One group per configuration.** Rows are grouped by their whole run config minus the seed
  (``row["config"]``; ``params`` compared key by key), so a sweep over ``steps`` × ``lr`` gives
  one group per (steps, lr) with its own seeds (``Analysis``). A later row of a seed replaces an
  earlier one.
* **Settings** (``Analysis.scopes``) are the configurations that differ only in the algorithm and
  its params; **tasks** (``Analysis.tasks``) the configurations that share the task fields.
* **Roles** come from the registry (``Spec.role``): a setting's baseline (``Analysis.baseline``,
  BC) and its reference (``Analysis.reference``, DAgger, or the configuration marked
  ``reference = true``); the normalisation anchors (the expert and random) are not contenders.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from alice_il.utils import stable_hash

#: Config fields that define the task (env, its knobs, the demonstrator and data) rather than the method.
TASK_FIELDS = ("env", "env_kwargs", "max_steps", "noise", "hide", "preset", "expert", "demos")
#: Config fields that are the same configuration whatever they say (recorded only).
_IGNORED = ("seed",)
#: Roles (``Spec.role``) of the normalisation anchors (random = 0, expert = 1): not contenders.
ANCHOR_ROLES = ("ceiling", "floor")


# -- roles -------------------------------------------------------------------------------------------


def role(algo: str) -> str:
    """The part a registered algorithm plays in a report (``Spec.role``); "" for a contender or a plug-in."""
    from alice_il.algorithms import api

    api.load_builtin()
    spec = api.REGISTRY.get(algo)
    return spec.role if spec is not None else ""


def is_baseline_variant(algo: str) -> bool:
    """Whether ``algo`` trains as the baseline does, under its own name or another (``bc-h`` is BC's
    train function on a view with history): not a method of its own in the zero-query question."""
    from alice_il.algorithms import api

    api.load_builtin()
    spec = api.REGISTRY.get(algo)
    return spec is not None and any(spec.train is s.train for s in api.REGISTRY.values() if s.role == "baseline")


def is_anchor(algo: str) -> bool:
    """Whether ``algo`` is a normalisation anchor (the expert, random): not a contender, and blind to history."""
    return role(algo) in ANCHOR_ROLES


@functools.lru_cache(maxsize=256)
def _reads_history_itself(algo: str) -> bool:
    """Whether the algorithm's learner reads previous actions at ``history = 0`` (``RunConfig.effective_history``; bc-h)."""
    from alice_il.experiments.config import RunConfig

    return RunConfig(algo=algo).effective_history > 0


# -- labels ------------------------------------------------------------------------------------------


def setting(row: dict[str, Any]) -> str:
    """A short label for the task knobs of a row."""
    if row.get("preset"):
        return str(row["preset"])
    bits = []
    if row.get("noise"):
        bits.append(f"noise={row['noise']}")
    if row.get("hide"):
        bits.append(f"hide={row['hide']}")
    if row.get("max_steps"):
        bits.append(f"T={row['max_steps']}")
    if row.get("hidden") not in (None, [64]):
        bits.append(f"hidden={row['hidden']}")
    return ", ".join(bits) or "default"


def params_label(name: str, p: dict[str, Any] | None) -> str:
    if not p:
        return name
    return f"{name}[" + ",".join(f"{k}={v}" for k, v in sorted(p.items())) + "]"


def is_plugin(algo: str) -> bool:
    """Whether ``algo`` is a plug-in's import path (``module:attr``)."""
    return ":" in algo


def algo_name(row: dict[str, Any]) -> str:
    """The name a report gives the row's algorithm: a plug-in's registered name, as its row records
    it (``algo_name``), unless a built-in has that name; else ``row["algo"]`` (a built-in's name, or
    the import path of a plug-in row that does not record its name)."""
    algo, name = str(row["algo"]), row.get("algo_name")
    if not is_plugin(algo) or not isinstance(name, str) or not name.strip() or is_plugin(name):
        return algo
    from alice_il.algorithms import api

    api.load_builtin()
    return algo if name in api.REGISTRY else name


def plugins_note(rows: Iterable[dict[str, Any]]) -> list[str]:
    """The footnote that names each plug-in of ``rows`` by its import path (with its version, source
    digest and needs, as its rows record them); empty without plug-ins."""
    seen: dict[str, dict[str, Any]] = {}
    for r in rows:
        if is_plugin(str(r.get("algo", ""))):
            seen.setdefault(str(r["algo"]), r)
    parts = []
    for algo, r in sorted(seen.items(), key=lambda x: (algo_name(x[1]), x[0])):
        bits = [f"version {r['algo_version']}" if r.get("algo_version") else "",
                f"source digest `{(r.get('plugins') or {}).get('algo')}`" if (r.get("plugins") or {}).get("algo") else "",
                "needs " + ", ".join(map(str, r["algo_needs"])) if isinstance(r.get("algo_needs"), list) else ""]
        what = "; ".join(b for b in bits if b)
        parts.append((f"`{algo_name(r)}` is the plug-in `{algo}`" if algo_name(r) != algo else f"`{algo}` is a plug-in")
                     + (f" ({what})" if what else ""))
    return ["* **Plug-ins**: " + "; ".join(parts) + "."] if parts else []


def algo_label(row: dict[str, Any]) -> str:
    """The algorithm (``algo_name``) with its params; "+H" marks a learner that reads its previous
    action(s) — not for an algorithm whose learner reads them by itself (BC+H is ``bc-h`` already)
    nor for the anchors, which ignore history — so that e.g. DAgger with and without history stay apart."""
    name = algo_name(row)
    h = int(row.get("history") or 0)
    if h and not _reads_history_itself(str(row["algo"])) and not is_anchor(str(row["algo"])):
        name += "+H" if h == 1 else f"+H{h}"
    return params_label(name, row.get("params") or {})


def algo_order(a: str) -> tuple[int, str]:
    """Registry order (``algorithms.api``), plug-ins last; ``a`` is a label such as ``bc+H`` or ``dagger[rounds=10]``."""
    from alice_il.algorithms import api

    return (api.order(a.split("[")[0].split("+")[0].split(" ")[0]), a)


class _Absent:
    def __repr__(self) -> str:
        return "—"


#: A config field a configuration does not have (a param of another algorithm, a field added later).
ABSENT: Any = _Absent()


def show(v: Any) -> str:
    """A config value as it reads in a table cell."""
    if v is ABSENT:
        return "—"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | dict):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def seeds_text(seeds: Iterable[int]) -> str:
    s = sorted(set(seeds))
    if not s:
        return "none"
    if len(s) >= 3 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}–{s[-1]}"
    if len(s) > 12:
        return ", ".join(map(str, s[:10])) + f", … ({len(s)} seeds)"
    return ", ".join(map(str, s))


# -- configurations ----------------------------------------------------------------------------------


def flat_config(row: dict[str, Any]) -> dict[str, Any]:
    """The row's run config minus the seed, ``params`` flattened to ``params.KEY`` (a hand-made row
    without ``config`` falls back to its own task and algorithm fields); a field the stored config
    lacks (written before the field existed) reads as ``RunConfig``'s default."""
    cfg = row.get("config")
    if not isinstance(cfg, dict):
        cfg = {k: row[k] for k in ("env", "algo", "demos", "noise", "hide", "history", "hidden", "max_steps", "preset",
                                   "eval_episodes", "params") if k in row}
    out = {**_defaults(), **{k: v for k, v in cfg.items() if k not in _IGNORED and k != "params"}}
    for k, v in sorted((cfg.get("params") or {}).items()):
        out[f"params.{k}"] = v
    return out


@functools.lru_cache(maxsize=1)
def _defaults_cached() -> str:
    from alice_il.experiments.config import RunConfig, to_dict

    d = to_dict(RunConfig())
    return json.dumps({k: v for k, v in d.items() if k not in _IGNORED and k != "params"})


def _defaults() -> dict[str, Any]:
    """``RunConfig``'s defaults: a config stored before a field existed reads as that field's default."""
    return dict(json.loads(_defaults_cached()))


def value_key(v: Any) -> str:
    """A config value as a comparable key (``ABSENT`` apart from every value)."""
    return "\x00absent" if v is ABSENT else json.dumps(v, sort_keys=True, default=str)


def config_id(row: dict[str, Any]) -> str:
    """A short hash of the configuration (the run config minus the seed)."""
    return stable_hash({k: value_key(v) for k, v in flat_config(row).items()}, n=10)


def by_seed(rows: Iterable[dict[str, Any]], key: str) -> dict[int, float]:
    """Seed → the rows' finite numeric ``key``."""
    out = {}
    for r in rows:
        v = r.get(key)
        if v is not None and isinstance(v, int | float) and math.isfinite(float(v)):
            out[int(r["seed"])] = float(v)
    return out


@dataclass
class Group:
    """The rows of one configuration (one per seed)."""

    config: dict[str, Any]
    rows: list[dict[str, Any]]
    duplicates: int = 0
    """Rows dropped because another row of this configuration had the same seed (the later row is kept)."""

    @property
    def first(self) -> dict[str, Any]:
        return self.rows[0]

    @property
    def algo(self) -> str:
        return str(self.first["algo"])

    @property
    def label(self) -> str:
        return algo_label(self.first)

    @property
    def params(self) -> dict[str, Any]:
        return {k[7:]: v for k, v in self.config.items() if k.startswith("params.") and v is not ABSENT}

    @property
    def seeds(self) -> list[int]:
        return sorted(int(r["seed"]) for r in self.rows)

    @property
    def n(self) -> int:
        return len(self.rows)

    def vals(self, key: str) -> np.ndarray:
        return np.array([np.nan if not isinstance(r.get(key), int | float) else float(r[key]) for r in self.rows])

    def by_seed(self, key: str) -> dict[int, float]:
        return by_seed(self.rows, key)

    @property
    def is_reference(self) -> bool:
        return any(bool(r.get("reference")) or bool((r.get("params") or {}).get("reference")) for r in self.rows)


@dataclass
class Analysis:
    """Rows grouped into configurations, with what varies and what is held constant."""

    rows: list[dict[str, Any]]
    groups: list[Group] = field(default_factory=list)
    varying: list[str] = field(default_factory=list)
    """Config fields (``params.KEY`` for params) with more than one value across the configurations."""
    constant: dict[str, Any] = field(default_factory=dict)
    extra: list[str] = field(default_factory=list)
    """Varying fields the markdown shows as columns (those env / setting / demos / algo do not tell apart)."""

    def __post_init__(self) -> None:
        by: dict[str, Group] = {}
        for r in self.rows:
            cfg = flat_config(r)
            k = json.dumps({a: value_key(b) for a, b in cfg.items()}, sort_keys=True)
            g = by.setdefault(k, Group(cfg, []))
            old = next((i for i, x in enumerate(g.rows) if int(x["seed"]) == int(r["seed"])), None)
            if old is None:
                g.rows.append(r)
            else:
                g.rows[old] = r
                g.duplicates += 1
        groups = list(by.values())
        keys = sorted({k for g in groups for k in g.config}, key=lambda k: (k.startswith("params."), k))
        for g in groups:
            g.config = {k: g.config.get(k, ABSENT) for k in keys}
            g.rows.sort(key=lambda r: int(r["seed"]))
        self.varying = [k for k in keys if len({value_key(g.config[k]) for g in groups}) > 1]
        self.constant = {k: groups[0].config[k] for k in keys if k not in self.varying} if groups else {}
        self.extra = [k for k in self.varying if k not in ("env", "algo", "demos") and not k.startswith("params.")
                      and not _determined(groups, k, lambda g: (g.first["env"], setting(g.first), g.first["demos"], g.label))]
        self.groups = sorted(groups, key=self._sort_key)

    def _sort_key(self, g: Group) -> tuple[Any, ...]:
        return (g.first["env"], setting(g.first), int(g.first["demos"]), tuple(sortable(g.config[k]) for k in self.extra),
                algo_order(g.label))

    def labels(self, g: Group) -> list[str]:
        """The table cells that name a configuration: env, setting, demos, algo, then the extra columns."""
        return [str(g.first["env"]), setting(g.first), str(g.first["demos"]), g.label, *(show(g.config[k]) for k in self.extra)]

    def header(self, *cols: str) -> list[str]:
        names = ["env", "setting", "demos", "algo", *self.extra, *cols]
        return ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]

    def scopes(self) -> list[list[Group]]:
        """Settings: configurations that differ only in the algorithm and its params (BC's comparisons)."""
        by: dict[str, list[Group]] = defaultdict(list)
        for g in self.groups:
            by[json.dumps({k: value_key(v) for k, v in g.config.items() if k != "algo" and not k.startswith("params.")},
                          sort_keys=True)].append(g)
        return list(by.values())

    def tasks(self) -> tuple[dict[str, list[Group]], dict[int, str]]:
        """Groups by task (``TASK_FIELDS`` and any varying field constant within every task), and
        the method label of each group (algorithm, params and the method fields that vary)."""
        def task_key(g: Group, fields: Sequence[str]) -> str:
            return json.dumps({k: value_key(g.config.get(k, ABSENT)) for k in fields}, sort_keys=True)

        task_fields = [k for k in TASK_FIELDS if k in self.varying]
        method_fields = [k for k in self.varying if k not in TASK_FIELDS and k != "algo" and not k.startswith("params.")]
        by_task: dict[str, list[Group]] = defaultdict(list)
        for g in self.groups:
            by_task[task_key(g, task_fields)].append(g)
        # a field that is constant within every task (a preset's history, say) belongs to the task
        method_fields = [k for k in method_fields
                         if any(len({value_key(g.config[k]) for g in gs}) > 1 for gs in by_task.values())]
        labels = {}
        for g in self.groups:
            extra = ", ".join(f"{k}={show(g.config[k])}" for k in method_fields)
            labels[id(g)] = params_label(algo_name(g.first), g.params) + (f" ({extra})" if extra else "")
        return by_task, labels

    def baseline(self, scope: list[Group]) -> Group | None:
        """The setting's baseline (the ``baseline`` role: BC): the plain algorithm or it with history
        (where the preset gives every learner history), default params first."""
        base = [g for g in scope if role(g.algo) == "baseline"
                and re.fullmatch(re.escape(g.algo) + r"(\+H\d*)?(\[.*\])?", g.label)]
        return min(base, key=lambda g: len(g.params)) if base else None

    def reference(self, scope: list[Group]) -> tuple[Group | None, str]:
        """The setting's reference (the ``reference`` role: DAgger): the configuration marked
        ``reference = true`` (a row field or a params key), else the one with default params; and
        why it was chosen."""
        daggers = [g for g in scope if role(g.algo) == "reference"]
        marked = [g for g in daggers if g.is_reference]
        if marked:
            why = "marked reference" + (f" (first of {len(marked)} marked)" if len(marked) > 1 else "")
            return marked[0], why
        plain = [g for g in daggers if not g.params]
        if plain:
            return plain[0], "default params" if len(daggers) > 1 else "the setting's DAgger"
        return None, (f"{len(daggers)} DAgger configurations, none marked reference or with default params" if daggers else "")


def sortable(v: Any) -> tuple[int, Any]:
    """A config value as a sort key: unset first, then numbers, then the rest by their JSON."""
    if v is ABSENT or v is None:
        return (0, "")
    if isinstance(v, int | float) and not isinstance(v, bool):
        return (1, float(v))
    return (2, value_key(v))


def _determined(groups: list[Group], k: str, label: Callable[[Group], Any]) -> bool:
    """Whether field ``k`` takes one value within every set of groups that share ``label``."""
    seen: dict[Any, str] = {}
    for g in groups:
        lab = json.dumps(label(g), default=str)
        if seen.setdefault(lab, value_key(g.config[k])) != value_key(g.config[k]):
            return False
    return True


def group(rows: list[dict[str, Any]]) -> list[Group]:
    """The rows' configurations (``Analysis(rows).groups``)."""
    return Analysis(rows).groups
