"""What made a results row: the code, the libraries, the platform, the demonstrations.

``code_digest(algo)`` hashes the package source that can change the numbers of a row of
algorithm ``algo``: every ``.py`` file under ``src/alice_il`` except the ones listed in
``NOT_RESULT_AFFECTING`` (the command line, suite orchestration, the store, the report, this
module, expert *training*, the preset table and the suite-file reader: a preset or a suite file
only fills in a row's config, and the resolved config is in the row's key, so their text can
change without touching any row) and except the files under ``algorithms/`` that neither ``algo``'s
module nor the runner (``RUNNER``, which makes every row) imports (statically, transitively,
package ``__init__`` files included; every file outside ``algorithms/`` counts) — so editing ALICE-FAIL leaves BC's rows valid, editing the
fitting code (imported by the runner) invalidates every row. Each file enters as its syntax
tree without docstrings (module, class, function and field docstrings; comments are not in it),
so a documentation edit changes no digest. The alice-il version and the versions of the numerical libraries a row goes through
are hashed too. ``code_digest()`` (no algorithm, or a plug-in) covers every result-affecting
file. A row's key includes it (and the expert's content digest, ``alice_il.experts.digest``),
so a row is never reused for other code or another expert. The platform (CPU model, thread
count) is recorded in every row but is not part of the key: bit-identical rows are promised on
one machine type and torch build, with one thread per worker.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import importlib.metadata
import json
import os
import platform
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from alice_il import __version__
from alice_il.blas import check_blas_core
from alice_il.types import Trajectory

if TYPE_CHECKING:
    from alice_il.algorithms.fit_cache import FitCache

PACKAGE = Path(__file__).resolve().parents[1]

#: Source files that cannot change a row's numbers (paths relative to the package; a path ending
#: in "/" names every file under that folder).
NOT_RESULT_AFFECTING = frozenset({
    "cli.py",
    "learn.py",  # the object API: it calls the algorithms as the functional API does, and writes no row
    "experiments/bench.py",
    "experiments/backends.py",
    "experiments/report.py",  # the report: its groups, tables, plots and statistics
    "experiments/groups.py",
    "experiments/tables.py",
    "experiments/header.py",
    "experiments/plots.py",
    "stats.py",
    "algorithms/builtin.py",  # the list of built-in algorithm modules
    "algorithms/sections.py",  # the algorithms' report sections
    "algorithms/alice/sections.py",
    "science/",  # the exact toy-MDP computations and the scaling experiment: they write no row
    "experiments/store.py",
    "experiments/provenance.py",
    "experiments/presets.py",
    "published.py",  # the tables the docs publish
    "experiments/diagnose.py",  # the diagnose command
    "experiments/logs.py",  # training-history files
    "experiments/plugin_rows.py",  # a plug-in row's name, needs and history (recorded, never in a key)
    "experiments/leaderboard.py",  # the ranked tables
    "experiments/migrate.py",  # re-keys verified rows
    "experiments/shipped.py",  # reads the shipped rows
    "experiments/ray_backend.py",  # where jobs run
    "experiments/ray_head.py",
    "experiments/suites.py",  # suite files: a suite only fills in a row's config
    "experiments/validate.py",  # checks that refuse bad input, never change a value
    "experts/train.py",  # the entry point of expert training
    "experts/recipes.py",  # the recipe tables, re-exported
    "experts/training/",  # expert training: recipes, the trainer, the SBX backend
})

#: The module that makes every row (its imports count for every algorithm).
RUNNER = "alice_il.experiments.runner"

#: Libraries whose versions are part of the digest.
LIBRARIES = ("torch", "numpy", "gymnasium", "stable-baselines3", "mujoco", "scipy")


def library_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def result_sources(root: Path = PACKAGE) -> list[Path]:
    """The package's result-affecting source files, sorted."""
    files = sorted(root.rglob("*.py"))
    return [f for f in files if not _not_result_affecting(f.relative_to(root).as_posix())]


def _not_result_affecting(path: str) -> bool:
    return path in NOT_RESULT_AFFECTING or any(path.startswith(p) for p in NOT_RESULT_AFFECTING if p.endswith("/"))


@functools.cache
def code_digest(algo: str | None = None, root: Path = PACKAGE) -> str:
    """16 hex digits over the source that can change a row of built-in algorithm ``algo`` (None or
    a plug-in: every result-affecting file), the version and the library versions.

    Memoised in the process, and on disk (``DIGEST_CACHE`` under the data folder, when it exists)
    by the path, ``st_mtime_ns`` and size of every ``.py`` file under ``root`` and the versions: an
    entry is used only while every one of those is unchanged, so a process whose sources are as
    they were hashes nothing (and imports no algorithm)."""
    versions = repr((__version__, sorted(library_versions().items())))
    stats = _source_stats(root)
    if root == PACKAGE:
        _check_unchanged_since_import(stats, algo)
    memo = _read_memo()
    entry = memo.get(str(root))
    if entry is not None and entry.get("stats") == stats and entry.get("versions") == versions:
        digest = entry.get("digests", {}).get(str(algo))
        if isinstance(digest, str):
            return digest
    else:
        entry = {"stats": stats, "versions": versions, "digests": {}}
    h = hashlib.sha256()
    for f in algorithm_sources(algo, root):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + _normalised(f) + b"\0")
    h.update(versions.encode())
    digest = h.hexdigest()[:16]
    if _source_stats(root) == stats:  # not edited while being hashed
        entry["digests"][str(algo)] = digest
        _write_memo({**memo, str(root): entry})
    return digest


#: The on-disk memo of ``code_digest`` (relative to the data folder).
DIGEST_CACHE = Path("cache") / "code_digest.json"


def _source_stats(root: Path) -> list[list[Any]]:
    """``[path, st_mtime_ns, st_size]`` of every ``.py`` file under ``root``, sorted."""
    out: list[list[Any]] = []
    for f in sorted(root.rglob("*.py")):
        st = f.stat()
        out.append([f.relative_to(root).as_posix(), st.st_mtime_ns, st.st_size])
    return out


def _affecting_stats(stats: list[list[Any]]) -> list[list[Any]]:
    """The entries of ``stats`` that this process counts as result-affecting, and this module's own
    (its rules say which files count)."""
    return [s for s in stats if s[0] == _SELF or not _not_result_affecting(s[0])]


def _check_unchanged_since_import(stats: list[list[Any]], algo: str | None) -> None:
    """Refuse to name the code of a row of ``algo`` once its result-affecting sources (or these rules)
    differ on disk from what they were when this process imported this module: the row would record
    a digest of code the process is not running (a file edited, added or removed while a command
    runs). Another algorithm's own files may change, and so may any file that cannot change a row."""
    now = {s[0]: s[1:] for s in _affecting_stats(stats)}
    then = {s[0]: s[1:] for s in _affecting_stats(_IMPORTED_STATS)}
    moved = {k for k in now.keys() | then.keys() if now.get(k) != then.get(k)}
    if moved and _SELF not in moved:
        mine = {f.relative_to(PACKAGE).as_posix() for f in algorithm_sources(algo, PACKAGE)}
        moved = {k for k in moved if k in mine or k not in now}  # a removed file always counts
    if moved:
        shown = sorted(moved)
        raise RuntimeError(f"alice_il's source changed on disk while this process ran ({', '.join(shown[:3])}"
                           f"{', …' if len(shown) > 3 else ''}): a row made now would record the digest of code it "
                           "is not running; restart the command (its finished rows are stored)")


def _memo_path() -> Path | None:
    from alice_il.utils import data_root

    try:
        root = data_root()
    except ValueError:  # a data folder that cannot be resolved: no memo (the commands refuse it)
        return None
    return root / DIGEST_CACHE if root.is_dir() else None


def _read_memo() -> dict[str, Any]:
    path = _memo_path()
    try:
        memo = json.loads(path.read_text()) if path is not None and path.is_file() else {}
    except (OSError, ValueError):  # unreadable or torn: computed again, and rewritten
        return {}
    return memo if isinstance(memo, dict) else {}


def _write_memo(memo: dict[str, Any]) -> None:
    """Best effort: a read-only or full data folder only costs the next process the hashing."""
    from alice_il.utils import atomic_write_text

    path = _memo_path()
    if path is None:
        return
    with contextlib.suppress(OSError):
        path.parent.mkdir(exist_ok=True)
        atomic_write_text(path, json.dumps(memo))


def algorithm_sources(algo: str | None, root: Path = PACKAGE) -> list[Path]:
    """The result-affecting files of a row of ``algo`` (module docstring), sorted."""
    files = result_sources(root)
    module = _builtin_module(algo)
    if module is None:
        return files
    algorithms = root / "algorithms"
    used = _closure([RUNNER, module], root)
    return [f for f in files if algorithms not in f.parents or f in used]


def _builtin_module(algo: str | None) -> str | None:
    """The module of a registered built-in algorithm; None for None, a plug-in or an unknown name."""
    from alice_il.algorithms import api

    api.load_builtin()
    spec = api.REGISTRY.get(algo) if algo is not None else None
    source = spec.source.split(":", 1)[0] if spec is not None else ""
    return source if source.startswith("alice_il.") else None


def _module_file(name: str, root: Path) -> Path | None:
    rel = Path(*name.split(".")[1:])
    if not rel.parts:
        return root / "__init__.py"
    for f in (root / rel.with_suffix(".py"), root / rel / "__init__.py"):
        if f.is_file():
            return f
    return None


def _closure(modules: list[str], root: Path) -> set[Path]:
    """Files of ``modules`` and of every package module they import, with their packages' ``__init__``."""
    seen: set[Path] = set()
    todo = list(modules)
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for i in range(1, len(parts) + 1):  # importing a.b.c runs a/__init__ and a/b/__init__ first
            f = _module_file(".".join(parts[:i]), root)
            if f is not None and f not in seen:
                seen.add(f)
                todo.extend(_imports(f, ".".join(parts[:i]), f.name == "__init__.py"))
    return seen


def _imports(f: Path, module: str, is_package: bool) -> list[str]:
    """The ``alice_il`` modules file ``f`` (module ``module``) imports anywhere in its body."""
    package = module if is_package else module.rpartition(".")[0]
    out: list[str] = []
    for node in ast.walk(ast.parse(f.read_bytes())):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            out += [base] + [f"{base}.{a.name}" for a in node.names]
    return [m for m in out if m == "alice_il" or m.startswith("alice_il.")]


def _normalised(f: Path) -> bytes:
    """File ``f``'s syntax tree without its documentation: comments are not in the tree, and every
    bare string statement — module, class and function docstrings, and the docstrings written
    under dataclass fields — is dropped (a statement that is only a string does nothing)."""
    tree = ast.parse(f.read_bytes())
    for node in ast.walk(tree):
        for name in ("body", "orelse", "finalbody"):
            block = getattr(node, name, None)
            if isinstance(block, list) and block and isinstance(block[0], ast.stmt):
                kept = [s for s in block if not _is_bare_string(s)]
                setattr(node, name, kept or [ast.Pass()])
    return ast.dump(tree).encode()


def _is_bare_string(stmt: ast.stmt) -> bool:
    return isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str)


@functools.cache
def platform_info() -> dict[str, Any]:
    """Recorded in every row (not part of its key)."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "machine": platform.machine(), "python": platform.python_version(),
            "torch": torch.__version__, "numpy": np.__version__, "torch_threads": torch.get_num_threads(),
            "blas_core": check_blas_core(), "mujoco": _version("mujoco"), "gymnasium": _version("gymnasium")}


#: The cache of fits (relative to the data folder), and the variable that turns it off.
FIT_CACHE = Path("cache") / "fits"
FIT_CACHE_VAR = "ALICE_IL_FIT_CACHE"


def fit_cache_on() -> bool:
    """``$ALICE_IL_FIT_CACHE``: unset or ``1`` caches fits, ``0`` trains every fit; anything else is refused."""
    from alice_il.types import ConfigError

    raw = os.environ.get(FIT_CACHE_VAR, "")
    if raw not in ("", "0", "1"):
        raise ConfigError(f"${FIT_CACHE_VAR} must be 1 (cache fits, the default) or 0 (train every fit), got {raw!r}; "
                          f"unset it or set e.g. {FIT_CACHE_VAR}=0")
    return raw != "0"


def fit_cache() -> FitCache | None:
    """The runner's cache of fits (``alice_il.algorithms.fit_cache``): ``<data>/cache/fits``, for this
    code (``code_digest()``) and platform (``platform_info()``); None when ``$ALICE_IL_FIT_CACHE`` is
    ``0`` or the data folder cannot be resolved."""
    from alice_il.algorithms.fit_cache import FitCache
    from alice_il.utils import data_root, stable_hash

    if not fit_cache_on():
        return None
    try:
        root = data_root()
    except ValueError:  # a data folder that cannot be resolved: no cache (the commands refuse it)
        return None
    return FitCache(root / FIT_CACHE, stable_hash({"code": code_digest(), "platform": platform_info()}, 32))


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def module_digest(name: str) -> str | None:
    """16 hex digits over the source file of module ``name`` (a plug-in algorithm, env or expert),
    or None if it has no readable source."""
    import importlib
    import inspect

    try:
        path = inspect.getsourcefile(importlib.import_module(name))
        return None if path is None else hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    except (ImportError, OSError, TypeError):
        return None


def demos_digest(trajs: list[Trajectory]) -> str:
    """16 hex digits over a demonstration set's observations, executed actions and labels (the
    data layer's ``alice_il.data.datasets.demos_digest``, which dataset loaders report too)."""
    from alice_il.data.datasets import demos_digest as digest

    return digest(trajs)


#: This module's path in the package, and the package's source stats when it was imported
#: (``_check_unchanged_since_import``).
_SELF = Path(__file__).resolve().relative_to(PACKAGE).as_posix()
_IMPORTED_STATS = _source_stats(PACKAGE)
