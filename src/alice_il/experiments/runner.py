"""Run cells: demonstrations → algorithm (all seeds of a cell batched) → evaluation → store."""

from __future__ import annotations

import contextlib
import functools
import importlib
import json
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from alice_il import __version__, seeds
from alice_il.algorithms import api
from alice_il.algorithms.fit_cache import using
from alice_il.data import Noise, RandomPolicy, collect_demos
from alice_il.envs import Space, make, space_of, supports_state
from alice_il.experiments.config import CellFailed, ConfigError, RunConfig, env_kwargs_of, json_ready, to_dict
from alice_il.experiments.logs import write_history
from alice_il.experiments.provenance import code_digest, demos_digest, fit_cache, module_digest, platform_info
from alice_il.experiments.store import Store, row_digest
from alice_il.experiments.validate import bc_config, check_algorithm, check_cell
from alice_il.experts import load_expert
from alice_il.experts.digest import expert_digest
from alice_il.metrics import evaluate, heldout_error, normalized_score
from alice_il.types import Policy
from alice_il.utils import describe_exception, format_exception, interrupted_by_signal, stable_hash


def demo_seed(seed: int) -> int:
    """Base reset seed of a run seed's demonstrations (episode i resets with base + i)."""
    return seeds.reset_seed(seed, "demos")


def heldout_seed(seed: int) -> int:
    return seeds.reset_seed(seed, "heldout")


def eval_seed(seed: int) -> int:
    """Base reset seed of a run seed's evaluation episodes (the same for every algorithm: paired)."""
    return seeds.reset_seed(seed, "eval")


#: Base reset seed of the episodes the expert and random reference returns are measured on.
REFERENCE_SEED = seeds.reset_seed(0, "reference")


def cell_label(cfg: RunConfig, seeds: Sequence[int] | None = None) -> str:
    """A cell as messages and reports name it (env, preset, algorithm, params, demos), and its seeds
    if given: ``CartPole-v1 bc demos=4 seeds 0-2``."""
    label = " ".join(str(x) for x in (cfg.env, cfg.preset, cfg.algo, cfg.params, f"demos={cfg.demos}") if x)
    if seeds is None:
        return label
    runs: list[list[int]] = []
    for s in sorted(int(x) for x in seeds):
        if runs and s == runs[-1][-1] + 1:
            runs[-1].append(s)
        else:
            runs.append([s])
    text = ",".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)
    return f"{label} seed{'s' if len(seeds) > 1 else ''} {text}"


@contextlib.contextmanager
def _failing(cfg: RunConfig, seeds: Sequence[int], stage: str) -> Iterator[None]:
    """Any failure inside as one ``CellFailed`` line, ``<cell>: <stage> failed: <cause>``; an interrupt
    and a ``ConfigError`` (an algorithm refusing the cell's settings, e.g. too few demos) pass as they are."""
    try:
        yield
    except (CellFailed, ConfigError):
        raise
    except KeyboardInterrupt as e:
        if interrupted_by_signal():  # Ctrl-C: the user stops the run
            raise
        raise CellFailed(f"{cell_label(cfg, seeds)}: {stage} failed: raised KeyboardInterrupt without an interrupt "
                         "(Ctrl-C)", format_exception(e)) from e
    except (Exception, SystemExit) as e:
        raise CellFailed(f"{cell_label(cfg, seeds)}: {stage} failed: {describe_exception(e)}", format_exception(e)) from e


def _kind(x: Any) -> str:
    name = type(x).__name__
    return "None" if x is None else f"{'an' if name[0].lower() in 'aeiou' else 'a'} {name}"


def _not_json(x: Any) -> bool:
    try:
        json.dumps(json_ready(x), allow_nan=False)
    except (TypeError, ValueError, RecursionError):
        return True
    return False


def check_result(result: Any, cfg: RunConfig, seeds: Sequence[int]) -> None:
    """What an algorithm's train returned is a ``TrainResult`` of one ``Trained`` per seed, each with
    a ``Policy`` (its own and those to ``also_evaluate``) and JSON row info; else one ``CellFailed`` line."""
    def fail(what: str) -> CellFailed:
        return CellFailed(f"{cell_label(cfg, seeds)}: {what}")

    if not isinstance(result, api.TrainResult):
        raise fail(f"train returned {_kind(result)}, not a TrainResult (return TrainResult([Trained(policy, info), "
                   "...], history), one Trained per member)")
    if not isinstance(result.members, list | tuple) or len(result.members) != len(seeds):
        n = len(result.members) if isinstance(result.members, list | tuple) else _kind(result.members)
        raise fail(f"train returned {n} policies for {len(seeds)} seeds (one Trained per member, in member order)")
    for s, t in zip(seeds, result.members):
        if not isinstance(t, api.Trained):
            raise fail(f"train returned {_kind(t)} for seed {s}, not a Trained(policy, info)")
        for name, p in {"policy": t.policy, **{f"also_evaluate[{k!r}]": v for k, v in t.also_evaluate.items()}}.items():
            if not isinstance(p, Policy) or not callable(p.act):
                raise fail(f"the {name} of seed {s} is {_kind(p)}, not a Policy (it needs act(obs, prev_actions, t) "
                           "and a history attribute)")
        if not isinstance(t.info, dict):
            raise fail(f"the row info of seed {s} is {_kind(t.info)}, not a dict")
        for k, v in t.info.items():
            if not isinstance(k, str) or _not_json(v):
                raise fail(f"row info {k!r} of seed {s} is {_kind(v)}, not JSON (numbers, strings, booleans, None, "
                           "and lists and dicts of them)")
    if not isinstance(result.history, list) or not all(isinstance(h, dict) for h in result.history):
        raise fail("train returned a history that is not a list of dicts (rows with a \"seed\" and a step key)")


def env_has_state(env_id: str, env_kwargs: dict[str, Any]) -> bool:
    env = make(env_id, **env_kwargs)
    try:
        return supports_state(env)
    finally:
        env.close()


def row_key(config: dict[str, Any], code: str, expert: str | None, plugins: dict[str, str | None] | None = None) -> str:
    """A row's key: its full run config (seed included), the code digest, the expert's content and
    the source of any plug-in (a ``module:attr`` algorithm, a ``module:Env-vN`` env)."""
    return stable_hash({"config": config, "code": code, "expert": expert, **({"plugins": plugins} if plugins else {})},
                       n=20)


def plugin_record(cfg: RunConfig, spec: api.Spec) -> dict[str, Any]:
    """What a row records of its plug-ins: import paths, versions (a module's ``__version__``) and
    source digests; empty for built-ins."""
    digests = plugin_digests(cfg)
    if not digests:
        return {}
    out: dict[str, Any] = {"plugins": digests}
    if ":" in cfg.algo:
        module = importlib.import_module(cfg.algo.split(":", 1)[0])
        out.update(algo_source=spec.source, algo_version=getattr(module, "__version__", None))
    return out


def plugin_digests(cfg: RunConfig) -> dict[str, str | None]:
    """Source digests of the cell's code from outside the package (empty for built-ins)."""
    out: dict[str, str | None] = {}
    if ":" in cfg.algo:
        out["algo"] = module_digest(cfg.algo.split(":", 1)[0])
    if ":" in cfg.env:
        out["env"] = module_digest(cfg.env.split(":", 1)[0])
    if cfg.dataset:
        out["dataset"] = _dataset_digest(cfg.dataset)
    return out


def _dataset_digest(spec: str) -> str | None:
    """Content digest of a dataset (its file's bytes; a Minari id by its stored files), cached by mtime."""
    from alice_il.data.datasets import load_dataset

    path = Path(spec)
    stamp = path.stat().st_mtime_ns if path.exists() else None
    return _dataset_digest_cached(spec, stamp) if stamp is not None else load_dataset(spec)[1].get("demos_digest")


@functools.lru_cache(maxsize=32)
def _dataset_digest_cached(spec: str, stamp: int) -> str | None:
    from alice_il.data.datasets import load_dataset

    return load_dataset(spec)[1].get("demos_digest")


def config_key(config: dict[str, Any]) -> str:
    """The run config alone (what ``--reuse-stale`` matches on)."""
    return stable_hash(config, n=20)


@functools.lru_cache(maxsize=64)
def _expert_digest_of(spec: str | None, env_id: str) -> str | None:
    return expert_digest(load_expert(spec, env_id))


def cell_keys(cfg: RunConfig, seeds: Sequence[int], expert: Any = None) -> dict[int, str]:
    """Row keys of a cell's seeds (``expert``: the loaded expert, or loaded from ``cfg.expert``)."""
    digest = expert_digest(expert) if expert is not None else _expert_digest_of(cfg.expert, cfg.env)
    code, plugins = code_digest(cfg.algo), plugin_digests(cfg)
    base = to_dict(cfg)  # the config of each seed: the cell's, with its seed
    return {int(s): row_key({**base, "seed": int(s)}, code, digest, plugins) for s in seeds}


def refs_key(cfg: RunConfig, expert_digest_: str | None) -> str:
    """Cache key of a cell's reference returns: env, knobs, the expert's content, code, episodes."""
    return stable_hash({"env": cfg.env, "kw": env_kwargs_of(cfg), "expert": expert_digest_, "code": code_digest("expert"),
                        "n": cfg.eval_episodes})


def reference_returns(cfg: RunConfig, expert: Any, space: Space, store: Store | None) -> tuple[float, float]:
    """Expert and random mean returns for the cell's env (cached in the store by the expert's
    content digest and the code digest, never by a card's id)."""
    kw = env_kwargs_of(cfg)
    key = refs_key(cfg, expert_digest(expert))
    cached = store.ref(key) if store else None
    if cached:
        return float(cached[0]), float(cached[1])
    e = evaluate(expert, cfg.env, n_episodes=cfg.eval_episodes, seed=REFERENCE_SEED, space=space, env_kwargs=kw)
    rand = RandomPolicy(space, seed=seeds.reset_seed(0, "random-policy"))
    r = evaluate(rand, cfg.env, n_episodes=cfg.eval_episodes, seed=REFERENCE_SEED, space=space, env_kwargs=kw)
    if store:
        store.put_ref(key, [e.return_mean, r.return_mean])
    return e.return_mean, r.return_mean


#: row fields that say how long the work took or how it was grouped, not what it computed
TIMING_FIELDS = ("wall_s", "group_train_s", "group_size", "platform")


def is_timing(key: str) -> bool:
    """A timing field: one of ``TIMING_FIELDS`` or an algorithm's own ``*_wall_s`` row info
    (GAIL's ``gail_wall_s``): it may differ between two runs of one row."""
    return key in TIMING_FIELDS or key.endswith("_wall_s")


def same_results(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The result fields in which two rows of one key differ (empty: the row reproduced)."""
    keys = {k for k in set(a) | set(b) if not is_timing(k)} - {"stale", "reused_from"}
    return sorted(k for k in keys if json_ready(a.get(k)) != json_ready(b.get(k)))


def run_cell(
    cfg: RunConfig,
    seeds: Sequence[int],
    *,
    store: Store | None = None,
    suite: str | None = None,
    progress: bool = True,
    log_root: Path | None = None,
    skip_done: bool = True,
    reuse_stale: bool = False,
    refs: tuple[float, float] | None = None,
) -> list[dict[str, Any]]:
    """Run one cell for several seeds (trained together); returns one results row per seed.

    With ``store`` and ``skip_done``, a seed whose row (same config, code and expert) is stored is
    not recomputed; ``reuse_stale`` also takes a stored row of the same config from other code or
    another expert, marked ``stale`` with the digests it came from. Rows computed here are
    committed in one transaction and never overwrite a stored row of the same key (``skip_done=False``
    recomputes and then keeps the stored row, so ``alice-il run`` cannot relabel a suite's row).
    ``refs``: the (expert, random) reference returns if the caller has them cached.
    A seed's row does not depend on which other seeds it is batched with.
    """
    api.resolve(cfg.algo)  # an unknown algorithm fails before anything is looked up
    keys = cell_keys(cfg, seeds)
    rows: dict[int, dict[str, Any]] = {}
    if store and skip_done:
        for s, k in keys.items():
            got = store.get(k) or (_stale(store, cfg, s) if reuse_stale else None)
            if got is not None:
                rows[s] = got
        store.add_member([keys[s] for s in rows if not rows[s].get("stale")], suite)
    todo = [int(s) for s in seeds if int(s) not in rows]
    if todo:
        for row in _run_seeds(cfg, todo, store, suite, progress, log_root, keys, refs):
            rows[row["seed"]] = row
    return [rows[int(s)] for s in seeds]


def _stale(store: Store, cfg: RunConfig, seed: int) -> dict[str, Any] | None:
    row = store.latest_for_config(config_key(to_dict(replace(cfg, seed=seed))))
    return None if row is None else {**row, "stale": True}


def _demonstrations(cfg: RunConfig, todo: list[int], expert: Any, space: Space, sim_state: bool, needed: bool,
                    progress: bool) -> tuple[list[list[Any]], list[list[Any]] | None, dict[str, Any]]:
    """Per seed: its demonstrations and held-out trajectories — collected from the expert, or drawn
    from ``cfg.dataset`` (``demos`` of its trajectories per seed, the held-out ones from the rest)."""
    if not needed:
        return [[] for _ in todo], None, {}
    kw = env_kwargs_of(cfg)
    if cfg.dataset:
        return _from_dataset(cfg, todo, space)
    if cfg.demo_start_scale != 1.0 and not sim_state:
        raise ConfigError(f"demo_start_scale = {cfg.demo_start_scale} needs a simulator state, which {cfg.env} "
                          "does not offer; use 1.0")
    noise = Noise(eps=cfg.noise) if space.discrete else Noise(sigma=cfg.noise)

    def collect(n: int, seed: int, show: bool = False) -> list[Any]:
        return collect_demos(cfg.env, expert, n, seed=seed, noise=noise, env_kwargs=kw, progress=show,
                             record_states=sim_state, start_scale=cfg.demo_start_scale)

    demo_sets = [collect(cfg.demos, demo_seed(s), progress) for s in todo]
    heldout = [collect(cfg.heldout, heldout_seed(s)) for s in todo] if cfg.heldout > 0 else None
    return demo_sets, heldout, {}


def _from_dataset(cfg: RunConfig, todo: list[int], space: Space) -> tuple[list[list[Any]], list[list[Any]] | None,
                                                                           dict[str, Any]]:
    from alice_il.data.datasets import load_dataset

    trajs, meta = load_dataset(str(cfg.dataset), space)
    if cfg.demos > len(trajs):
        raise ConfigError(f"run.demos = {cfg.demos} but dataset {cfg.dataset} holds {len(trajs)} trajectories; "
                          f"set demos <= {len(trajs)}")
    demo_sets, heldout = [], []
    for s in todo:  # each seed its own draw of `demos` trajectories; all of them when demos = their number
        order = np.arange(len(trajs)) if cfg.demos == len(trajs) else seeds.rng(s, "demos").permutation(len(trajs))
        demo_sets.append([trajs[i] for i in order[: cfg.demos]])
        heldout.append([trajs[i] for i in order[cfg.demos : cfg.demos + cfg.heldout]])
    if cfg.heldout and any(len(h) < cfg.heldout for h in heldout):
        warnings.warn(f"dataset {cfg.dataset} holds {len(trajs)} trajectories: after demos = {cfg.demos} per seed, "
                      f"{len(trajs) - cfg.demos} (not heldout = {cfg.heldout}) are left for the held-out error "
                      "(rows record heldout_trajectories)", stacklevel=2)
    # labels_from: the policy that made (and labelled) the data, not the row's expert; dataset_labels:
    # "labels" (the dataset's expert labels) or "actions" (its executed actions stand in)
    info = {"dataset": cfg.dataset, "dataset_digest": meta.get("demos_digest"),
            "labels_from": meta.get("policy") or "dataset", "dataset_labels": meta.get("labels_from"),
            "heldout_trajectories": min(cfg.heldout, len(trajs) - cfg.demos)}
    return demo_sets, (heldout if all(heldout) else None), info


def _run_seeds(cfg: RunConfig, todo: list[int], store: Store | None, suite: str | None, progress: bool,
               log_root: Path | None, keys: dict[int, str], refs: tuple[float, float] | None) -> list[dict[str, Any]]:
    check_cell(cfg, todo, store)  # everything checkable (env, expert, params, seeds, store) before any work
    t0 = time.perf_counter()
    kw = env_kwargs_of(cfg)
    space = space_of(make(cfg.env, **kw))
    expert = load_expert(cfg.expert, cfg.env)
    if expert.space.discrete != space.discrete or expert.space.n_actions != space.n_actions:
        raise ConfigError(f"expert {cfg.expert or 'zoo'} acts in {expert.space} but {cfg.env} needs {space}")
    sim_state = env_has_state(cfg.env, kw)
    spec, acfg, needs = check_algorithm(cfg, sim_state)
    demo_sets, heldout, data_info = _demonstrations(cfg, todo, expert, space, sim_state, "demos" in needs, progress)
    expert_ret, random_ret = refs or reference_returns(cfg, expert, space, store)
    members = tuple(api.Member(s, d, api.CountingExpert(expert) if "expert" in needs else None)
                    for s, d in zip(todo, demo_sets))
    task = api.TrainInputs(cfg.env, kw, space, members, bc_config(cfg), sim_state, progress)
    t_train = time.perf_counter()
    with _failing(cfg, todo, "train"), using(fit_cache()):  # fits made before are read, not trained again
        result = spec(task, acfg)
        train_s = time.perf_counter() - t_train
        check_result(result, cfg, todo)
    queries = [m.expert.queries if m.expert is not None else 0 for m in members]  # counted here, not reported
    with _failing(cfg, todo, "evaluation"):  # the policies, their rows and the history
        if log_root is not None and result.history:
            write_history(log_root / f"{cfg.env.replace('/', '_').replace(':', '_')}-{cfg.algo.replace(':', '_')}-"
                          f"{stable_hash(cfg.cell())}", result.history)
        provenance = {"version": __version__, "code_digest": code_digest(cfg.algo), "expert_id": expert.id,
                      "expert_digest": expert_digest(expert), "platform": platform_info(), **plugin_record(cfg, spec)}
        out = []
        for i, (s, trained) in enumerate(zip(todo, result.members)):
            t_eval = time.perf_counter()
            ev = evaluate(trained.policy, cfg.env, n_episodes=cfg.eval_episodes, seed=eval_seed(s), space=space,
                          expert=expert, env_kwargs=kw)
            config = to_dict(replace(cfg, seed=s))
            row: dict[str, Any] = {
                "env": cfg.env,
                "algo": cfg.algo,
                "seed": s,
                "demos": cfg.demos,
                "return_mean": ev.return_mean,
                "return_std": ev.return_std,
                "expert_return_mean": expert_ret,
                "random_return_mean": random_ret,
                "normalized_score": normalized_score(ev.return_mean, expert_ret, random_ret),
                "mismatch": ev.mismatch,
                "mismatch_mse": ev.mismatch_mse,
                "action_distance": ev.action_distance,
                "heldout_error": heldout_error(trained.policy, heldout[i], space) if heldout else None,
                "wall_s": (train_s / len(todo)) + (time.perf_counter() - t_eval) + ((t_train - t0) / len(todo)),
                "group_train_s": train_s,
                "group_size": len(todo),
                **provenance,
                "demos_digest": demos_digest(demo_sets[i]) if "demos" in needs else None,
                **data_info,
                "noise": cfg.noise,
                "hide": list(cfg.hide),
                "history": cfg.effective_history,
                "hidden": list(cfg.hidden),
                "max_steps": cfg.max_steps,
                "preset": cfg.preset,
                "eval_episodes": cfg.eval_episodes,
                "val_fraction": task.bc.val_fraction,
                "params": cfg.params,
                "config": config,
            }
            row.update({k: v for k, v in trained.info.items() if k not in row})  # never over computed fields
            row["expert_queries"] = queries[i]
            for name, other in trained.also_evaluate.items():
                e2 = evaluate(other, cfg.env, n_episodes=cfg.eval_episodes, seed=eval_seed(s), space=space, expert=expert,
                              env_kwargs=kw)
                row[f"{name}_return"], row[f"{name}_mismatch"] = e2.return_mean, e2.mismatch
            row = json_ready(row)
            row["row_digest"] = row_digest(row)  # the content hash an import checks (store.row_digest)
            out.append(row)
    if store:  # the cell's seeds in one transaction; a key already stored keeps its row
        store.put_many([(keys[r["seed"]], config_key(r["config"]), r["config"], r) for r in out], suite)
    return out


def summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    r = np.array([x["return_mean"] for x in rows])
    return {"mean": float(r.mean()), "std": float(r.std())}
