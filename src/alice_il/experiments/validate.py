"""Checks that need an env, an expert, files or the results store, run before any work.

``RunConfig.check`` (``config.py``) range-checks each setting on its own; this module checks
what needs more than the value: the env (it makes, its observations match its space, its
episodes end, the ``env_kwargs`` are accepted), the learner's view against the env (hide indices,
head), the expert (loads, returns valid actions), the algorithm's params, the seeds, the
results store (opens, is writable), the data folder and output paths, and the environment
variables. ``check_cell`` runs at the start of every cell (``runner``), ``check_suite`` for a
whole suite before its first cell (``bench``). Every failure is one ``ConfigError`` (or the
``EnvError`` / ``ExpertError`` / ``DataError`` of the layer that found it): one line naming the
field, the bad value and the fix.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sqlite3
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from alice_il.envs import Space, check_env, has_time_limit, make, space_of, state_size
from alice_il.experiments.config import SEED_LIMIT, ConfigError, RunConfig, check_range, env_kwargs_of
from alice_il.experiments.provenance import fit_cache_on
from alice_il.experiments.store import Store, default_path
from alice_il.utils import data_root, describe_exception, inside_data, make_dir

if TYPE_CHECKING:
    from alice_il.algorithms.api import Spec
    from alice_il.algorithms.bc import BCConfig

#: Environment variables holding positive integers, with their upper bounds.
INT_ENV_VARS = {"ALICE_IL_WORKERS": 1024, "ALICE_IL_THREADS": 1024}
_SAFE_NAME = re.compile(r"\w[\w.+ -]*")


def check_env_vars() -> None:
    """``ALICE_IL_WORKERS`` / ``ALICE_IL_THREADS``, when set, are positive integers;
    ``ALICE_IL_FIT_CACHE``, when set, is 0 or 1."""
    fit_cache_on()
    for var, hi in INT_ENV_VARS.items():
        raw = os.environ.get(var)
        if raw:
            try:
                value: Any = int(raw)
            except ValueError:
                value = raw
            check_range(f"${var}", value, 1, hi, integer=True, fix=f"unset it or set e.g. {var}=2")


def check_seeds(seeds: Sequence[int], where: str = "seeds") -> list[int]:
    """Distinct integers in [0, 2**31)."""
    out = list(seeds)
    for s in out:
        check_range(f"{where}: each seed", s, 0, SEED_LIMIT, integer=True, hi_open=True)
    if len(set(out)) != len(out):
        raise ConfigError(f"{where} lists a seed twice: {out}; give distinct seeds")
    return out


def check_task(env_id: str, env_kwargs: dict[str, Any], field: str = "run.max_steps") -> tuple[Space, int | None]:
    """Make the env with its kwargs, probe reset/step against its spaces, and refuse one whose
    episodes never end on their own. Returns its ``Space`` and simulator-state size (or None)."""
    env = make(env_id, **env_kwargs)
    try:
        space = space_of(env)
        check_env(env, env_id)
        if not has_time_limit(env):
            raise ConfigError(
                f"{field}: env {env_id} has no time limit (no max_episode_steps, no TimeLimit, no horizon), "
                "so an episode may never end; set a horizon: --max-steps T (max_steps = T in a suite)"
            )
        return space, state_size(env, env_id)
    finally:
        env.close()


def check_learner(hide: Sequence[int], hidden: Sequence[int], history: int, head: str, space: Space, where: str) -> None:
    """The learner's view and head fit the env: hide indices within its observation (not all of
    them) and a head for its kind of actions. Imports no torch."""
    from alice_il.learner_config import PolicyConfig

    try:
        PolicyConfig(hidden=tuple(hidden), head=head, history=history, hide=tuple(hide)).resolved(space)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from e
    n_obs = int(space.obs_shape[0])
    if len(set(hide)) >= n_obs:
        raise ConfigError(f"{where}.hide hides all {n_obs} observation indices {sorted(set(hide))}; keep at least one visible")


def trust_expert(spec: str | None) -> None:
    """``--trust-pickle``: allow the SB3 zip (and VecNormalize file) named by ``spec`` to be unpickled."""
    from alice_il.experts.load import trust_pickle
    from alice_il.experts.spec import split_spec

    if spec:
        model, vn = split_spec(spec)
        if model.endswith(".zip"):
            trust_pickle(model, *([vn] if vn else []))


def check_torch_free(cfg: RunConfig, seeds: Sequence[int] = (), cache: dict[str, Any] | None = None
                     ) -> tuple[Space, int | None]:
    """The part of ``check_cell`` that imports no torch, so its refusals take a second: the seeds,
    the env (made and probed), the learner's view of it, the algorithm's name and the expert spec's
    files (``experts.spec.check_spec``); the env's ``Space`` and state size. A plug-in algorithm
    is imported first: its module may register the env it runs on."""
    from alice_il.algorithms import api
    from alice_il.experts.spec import check_spec

    cache = {} if cache is None else cache
    if ":" in cfg.algo:
        api.resolve(cfg.algo)
    check_seeds(seeds)
    kw = env_kwargs_of(cfg)
    task_key = json.dumps([cfg.env, kw], sort_keys=True, default=str)
    if task_key not in cache:
        cache[task_key] = check_task(cfg.env, kw)
    space, state_dim = cache[task_key]
    check_learner(cfg.hide, cfg.hidden, cfg.effective_history, cfg.head, space, "run")
    api.check_name(cfg.algo)
    check_spec(cfg.expert)
    return space, state_dim


def bc_config(cfg: RunConfig) -> BCConfig:
    """The run's learner settings (class, view, optimisation, validation split) as a ``BCConfig``."""
    from alice_il.algorithms import api
    from alice_il.algorithms.bc import BCConfig
    from alice_il.learner_config import FitConfig, PolicyConfig

    c = cfg
    return BCConfig(
        policy=PolicyConfig(hidden=c.hidden, head=c.head, history=c.effective_history, hide=c.hide),
        fit=FitConfig(lr=c.lr, steps=c.steps, batch_size=c.batch_size, weight_decay=c.weight_decay, standardize=c.standardize, checkpoint=c.checkpoint),
        val_fraction=c.val_fraction if c.val_fraction is not None else api.resolve(c.algo).val_fraction,  # its default
    )


def check_algorithm(cfg: RunConfig, sim_state: bool) -> tuple[Spec, Any, frozenset[str]]:
    """The cell's algorithm, its parsed params and what it needs; refuses (before any work) bad
    params and a simulator state the env lacks. Imports the algorithm's own module only (no torch
    for a built-in algorithm; a plug-in's module imports what it imports)."""
    from alice_il.algorithms import api

    spec = api.resolve(cfg.algo)
    acfg = spec.parse(cfg.params, bc_config(cfg), where=f"params ({cfg.algo})")
    try:
        needs = spec.needs_of(acfg)
    except (Exception, SystemExit) as e:  # a plug-in's needs_for failed
        raise ConfigError(f"params ({cfg.algo}): its needs_for failed: {describe_exception(e)}") from e
    if "sim_state" in needs and not sim_state:
        hint = f"; {spec.no_state_hint}" if spec.no_state_hint else ""
        raise ConfigError(f"{cfg.algo} with these params needs a simulator state, which {cfg.env} does not offer "
                          f"(define get_sim_state()/set_sim_state() on the env){hint}")
    return spec, acfg, needs


def check_cell(cfg: RunConfig, seeds: Sequence[int] = (), store: Store | None = None,
               cache: dict[str, Any] | None = None) -> None:
    """Everything about one cell that can be checked before demonstrations are collected: the
    algorithm and its params, the seeds, the env and the learner's view of it, the expert, and
    (given ``store``) that the results store is writable. ``cache`` shares env / expert checks
    between the cells of a suite."""

    cache = {} if cache is None else cache
    space, state_dim = check_torch_free(cfg, seeds, cache)
    check_algorithm(cfg, sim_state=state_dim is not None)  # imports the algorithm's module: after the checks above
    from alice_il.experts import load_expert

    expert_key = json.dumps(["expert", cfg.env, cfg.expert])
    if expert_key not in cache:
        cache[expert_key] = load_expert(cfg.expert, cfg.env)
    expert = cache[expert_key]
    if expert.space.discrete != space.discrete or expert.space.n_actions != space.n_actions:
        raise ConfigError(f"run.expert {cfg.expert or 'zoo'} acts in {expert.space} but {cfg.env} needs {space}")
    if cfg.dataset:  # the user's demonstrations: readable, fitting the env, enough of them
        from alice_il.data.datasets import load_dataset

        data_key = json.dumps(["dataset", cfg.dataset, cfg.env])
        if data_key not in cache:
            cache[data_key] = len(load_dataset(cfg.dataset, space)[0])
        n = cache[data_key]
        if cfg.demos > n:
            raise ConfigError(f"run.demos = {cfg.demos} but dataset {cfg.dataset} holds {n} trajectories; "
                              f"set demos <= {n}")
        if cfg.heldout > 0 and cfg.demos == n:
            raise ConfigError(f"run.heldout = {cfg.heldout} but dataset {cfg.dataset}'s {n} trajectories are all "
                              f"demonstrations (demos = {n}): none is left for the held-out error; set heldout = 0, "
                              f"or demos < {n}")
        for name, value, neutral in (("noise", cfg.noise, 0.0), ("demo_start_scale", cfg.demo_start_scale, 1.0)):
            if value != neutral:
                raise ConfigError(f"run.{name} = {value} cannot apply to demonstrations read from dataset "
                                  f"{cfg.dataset} (they are already collected); set {name} = {neutral} (a preset's "
                                  "value too), or collect them with `alice-il demos collect`")
    elif cfg.demo_start_scale != 1.0 and state_dim is None:
        raise ConfigError(f"run.demo_start_scale = {cfg.demo_start_scale} needs a simulator state, which {cfg.env} "
                          "does not offer; use 1.0")
    if store is not None:
        check_store(store)


def check_suite(suite: Any, seeds: Sequence[int], store: Store | None = None, workers: int | None = None,
                *, write: bool = True, plugins: bool = True) -> None:
    """The whole suite before its first cell: every cell (``check_cell``), the seeds, the worker
    count, the environment variables and (``write``) that the results store is writable. Without
    ``plugins`` (a report from stored rows, which runs nothing) the cells of plug-in algorithms are
    not checked, so their code need not be importable."""
    check_env_vars()
    if workers is not None:
        check_range("--workers", workers, 1, INT_ENV_VARS["ALICE_IL_WORKERS"], integer=True)
    check_seeds(seeds, "--seeds")
    if suite.trust_pickle:
        for cell in suite.cells:
            trust_expert(cell.expert)
    cache: dict[str, Any] = {}
    for i, cell in enumerate(suite.cells):
        if not plugins and ":" in cell.algo:
            continue
        try:
            check_cell(cell, seeds, None, cache)
        except ConfigError as e:
            if getattr(suite, "commit", None) and f"params ({cell.algo})" in str(e):  # an older version's options
                raise suite.stale_params(cell) from e
            label = " ".join(str(x) for x in (cell.env, cell.preset, cell.algo) if x)
            raise type(e)(f"suite {suite.name}, cell {i + 1} of {len(suite.cells)} ({label}): {e}") from e
        except ValueError as e:  # the layers' errors: say which cell
            label = " ".join(str(x) for x in (cell.env, cell.preset, cell.algo) if x)
            raise type(e)(f"suite {suite.name}, cell {i + 1} of {len(suite.cells)} ({label}): {e}") from e
    if write:
        s = store if store is not None else open_store()
        try:
            check_store(s)
        finally:
            if store is None:
                s.close()


def check_writable_dir(path: str | Path, what: str) -> Path:
    """``path`` as a directory we can write (created if missing; never through a symlink out of
    the data folder, ``utils.inside_data``), or a ``ConfigError``."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{what} {p} is a file, not a directory; pass a directory")
    try:
        make_dir(p)
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        raise ConfigError(f"{what} {p} is not a writable directory ({e.strerror or e}); pass a directory you can write") from e
    return p


def check_out_file(path: str | Path, what: str = "--out") -> Path:
    """A file path we can write: not a directory, in a writable directory."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what} {p} is a directory; pass a file path such as {p / 'demos.npz'}")
    check_writable_dir(p.parent, f"{what}'s directory")
    return p


#: What alice-il writes in the data folder: the store, the demonstration and expert caches, the
#: reports, local Minari datasets.
DATA_ENTRIES = ("results.sqlite", "demos", "experts", "reports", "minari")


def check_data_dir() -> Path:
    """The data folder (``$ALICE_IL_DATA`` or ``./data``; not a symlink loop) is a writable
    directory, and none of its ``DATA_ENTRIES`` is a symlink out of it (``utils.inside_data``,
    which every writer also calls): checked before any work."""
    root = check_writable_dir(data_root(), "data folder ($ALICE_IL_DATA)")
    for name in DATA_ENTRIES:
        inside_data(root / name)
    return root


def report_dir(name: str, out: str | Path | None = None) -> Path:
    """Where a suite's report goes: ``out`` if given (checked writable), else
    ``<data>/reports/<name>``, refusing a name that would leave ``<data>/reports`` and a
    ``reports`` folder that is a symlink out of the data folder."""
    if out is not None:
        return check_writable_dir(out, "--out")
    base = check_data_dir() / "reports"
    if not _SAFE_NAME.fullmatch(name):
        raise ConfigError(
            f"suite name {name!r} would write its report outside {base}; name the suite file plainly "
            "(letters, digits, '.', '-', '_') or pass --out DIR"
        )
    return check_writable_dir(inside_data(base / name).resolve(), "report directory")


def open_store(path: str | Path | None = None, *, read_only: bool = False) -> Store:
    """The results store, opened and integrity-checked (``PRAGMA quick_check``); one-line errors.
    ``read_only`` (every command that only reads rows) opens it with SQLite's ``mode=ro``: nothing
    is created or changed, and a missing store reads as no rows."""
    if path is not None:
        p = Path(path)
    else:
        p = default_path() if read_only else check_data_dir() / default_path().name
    if p.is_dir():
        raise ConfigError(f"results store {p} is a directory; remove it or set $ALICE_IL_DATA to another folder")
    try:
        store = Store(p, read_only=read_only)
        ok = store.db.execute("PRAGMA quick_check").fetchone()
    except (sqlite3.Error, OSError) as e:
        if "readonly" in str(e) and not read_only:
            raise _not_writable(p, e) from e
        if "locked" in str(e):
            raise ConfigError(f"results store {p} is locked by another process (a long write, or a program holding "
                              "it open) and stayed locked for 60 s; wait for it to finish and re-run, or close the "
                              "program that holds it") from e
        raise ConfigError(
            f"results store {p} cannot be opened ({type(e).__name__}: {e}); move the file away "
            "or set $ALICE_IL_DATA to another folder"
        ) from e
    if not ok or ok[0] != "ok":
        store.close()
        raise ConfigError(f"results store {p} is damaged ({ok}); move the file away or set $ALICE_IL_DATA to another folder")
    return store


def check_store(store: Store) -> None:
    """The store accepts a write (tried, then rolled back): checked before training, so a
    read-only database cannot lose a finished run."""
    try:
        store.db.execute("INSERT OR REPLACE INTO refs VALUES ('__alice_il_write_check__', 'null')")
        store.db.rollback()
    except sqlite3.Error as e:
        with contextlib.suppress(sqlite3.Error):
            store.db.rollback()
        raise _not_writable(store.path, e) from e


def _not_writable(path: Path, e: Exception) -> ConfigError:
    return ConfigError(
        f"results store {path} is not writable ({e}); fix its permissions, set $ALICE_IL_DATA "
        "to a writable folder, or pass --no-store"
    )
