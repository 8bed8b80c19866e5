"""Suite files: the benchmark suites shipped in the package, and studies run by path.

A suite file is the grid format of ``alice_il.experiments.suites`` (``description``, ``seeds``,
``[defaults]``, ``[[grid]]`` tables, ``trust_pickle``, ``cell_timeout``) with two more keys:

```toml
kind = "study"            # "benchmark" (the suites shipped in the package) or "study" (default)
[sets]                    # named lists: a [[grid]] value "@NAME" is the list sets.NAME written out
classic = ["cartpole/easy", "cartpole/hard", "acrobot/goldilocks"]
[[grid]]
preset = "@classic"
algo = ["bc", "dagger"]
```
A file's cells are exactly those of the same file with every ``"@NAME"`` replaced by its list,
so a named list changes no cell and no row key. The benchmark suites ship in
``alice_il/experiments/suites/`` and run by name (``alice-il bench regimes``); a study is a
folder of its own (its ``suite.toml`` and a README) and runs by path
(``alice-il bench studies/fail-guard/suite.toml``). A file named ``suite.toml`` takes its
folder's name, which names its report folder and labels its rows in the results store.
Everything is checked on loading, before any work, each fault in one line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from alice_il.experiments.config import ConfigError, RunConfig, check_preset_key, check_range, from_dict
from alice_il.experiments.presets import apply_preset
from alice_il.experiments.suites import MAX_CELL_TIMEOUT, Suite, _axes, _read, builtin_suites, seed_list

#: What a suite file is: a shipped benchmark suite, or a study (a measurement that decided something).
KINDS = ("benchmark", "study")

#: The built-in experiment that is not a grid of cells (``alice_il.experiments.scaling``).
SCALING = "scaling"

_TOP_LEVEL = {"description", "seeds", "defaults", "grid", "trust_pickle", "cell_timeout", "kind", "sets"}


@dataclass(frozen=True)
class SuiteFile(Suite):
    """A suite as loaded from its file: its cells, seeds and settings, and its ``kind``."""

    kind: str = "study"


def load_suite(name_or_path: str, *, overrides: dict[str, Any] | None = None) -> SuiteFile:
    """The suite of a built-in name or a path to a ``.toml`` file, every cell checked."""
    name, raw = _read_file(name_or_path)
    for k in raw:
        if k not in _TOP_LEVEL:
            raise ConfigError(f"unknown top-level key {k!r} in suite {name}; allowed: {sorted(_TOP_LEVEL)}")
    kind = raw.get("kind", "study")
    if kind not in KINDS:
        raise ConfigError(f"suite {name}: kind must be one of {', '.join(map(repr, KINDS))}, got {kind!r}")
    for k, tp, what in (("description", str, "a string"), ("defaults", dict, "a table ([defaults])"),
                        ("trust_pickle", bool, "true or false")):
        if k in raw and not isinstance(raw[k], tp):
            raise ConfigError(f"suite {name}: {k} must be {what}, got {raw[k]!r}")
    if "cell_timeout" in raw:
        check_range(f"suite {name}: cell_timeout", raw["cell_timeout"], 0, MAX_CELL_TIMEOUT,
                    fix="seconds per job; 0 for no limit")
    grids = raw.get("grid", [{}])
    if not isinstance(grids, list) or not grids or not all(isinstance(g, dict) for g in grids):
        raise ConfigError(f"suite {name}: grid must be one or more [[grid]] tables, got {grids!r}; "
                          "leave it out for a single cell of the defaults")
    if overrides is not None and not isinstance(overrides, dict):
        raise ConfigError(f"suite {name}: overrides must be a dict, got {overrides!r}")
    sets = _sets(raw.get("sets", {}), name)
    defaults = dict(raw.get("defaults", {}))
    for k, v in defaults.items():
        if _set_name(v) is not None:
            raise ConfigError(f"suite {name}: [defaults] {k} = {v!r}: a named list is a grid axis; "
                              "move it into a [[grid]] table")
    cells: list[RunConfig] = []
    seen = set()
    for g in grids:
        for combo in _axes({k: _expand(k, v, sets, name) for k, v in g.items()}, f"suite {name}"):
            d = apply_preset(check_preset_key({**defaults, **combo, **(overrides or {})}, f"suite {name}"))
            if "seed" in d:
                raise ConfigError(f"suite {name}: set 'seeds' at the top level, not 'seed' in a cell")
            cfg = from_dict(RunConfig, d, where=f"suite {name}")  # an unknown key: the nearest one
            if repr(cfg) not in seen:
                seen.add(repr(cfg))
                cells.append(cfg)
    seeds = seed_list(raw.get("seeds", 7), f"suite {name}: seeds")
    timeout = (float(raw["cell_timeout"]) or None) if "cell_timeout" in raw else None
    return SuiteFile(name, str(raw.get("description", "")), seeds, cells, bool(raw.get("trust_pickle", False)),
                     timeout, kind)


def benchmark_suites() -> list[str]:
    """The built-in suites of kind ``benchmark``, sorted."""
    return [n for n in builtin_suites() if load_suite(n).kind == "benchmark"]


def studies(root: str | Path = "studies") -> list[Path]:
    """The ``suite.toml`` of every study folder under ``root`` (none if it is not a folder), sorted."""
    return sorted(Path(root).glob("*/suite.toml"), key=lambda p: p.parent.name)


def _read_file(name_or_path: str) -> tuple[str, dict[str, Any]]:
    p = Path(name_or_path)
    study = Path("studies") / name_or_path / "suite.toml"
    if p.suffix != ".toml" and name_or_path not in builtin_suites() and study.is_file():
        raise ConfigError(f"suite {name_or_path!r} is a study, not a built-in suite: run it by path, "
                          f"alice-il bench {study}")
    name, raw = _read(name_or_path)
    return (p.parent.resolve().name if p.name == "suite.toml" else name), raw


def _sets(sets: Any, suite: str) -> dict[str, list[Any]]:
    if not isinstance(sets, dict):
        raise ConfigError(f"suite {suite}: sets must be a table ([sets]) of named lists, got {sets!r}")
    for k, v in sets.items():
        if not isinstance(v, list) or not v:
            raise ConfigError(f"suite {suite}: sets.{k} must be a non-empty list, got {v!r}")
    return sets


def _set_name(v: Any) -> str | None:
    return v[1:] if isinstance(v, str) and v.startswith("@") else None


def _expand(key: str, value: Any, sets: dict[str, list[Any]], suite: str) -> Any:
    """A [[grid]] value with a named list ``"@NAME"`` replaced by the list itself."""
    ref = _set_name(value)
    if ref is None:
        return value
    if ref not in sets:
        known = ", ".join(sorted(sets)) or "none (add a [sets] table)"
        raise ConfigError(f"suite {suite}: {key} = {value!r} names no list in [sets]; its lists: {known}")
    return list(sets[ref])
