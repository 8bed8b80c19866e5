"""Demonstrations on disk: one documented, versioned format (``.npz``, no pickle).

Format ``alice-il-demos`` version 1 — a NumPy ``.npz`` archive (loaded with
``allow_pickle=False``) holding, for n trajectories with lengths T_i:

=============  ===========================  =============================================
key            shape                        meaning
=============  ===========================  =============================================
``meta``       () str                       JSON: format, version, env_id, env_kwargs,
                                            expert id, noise, seed, n, alice-il version
``lengths``    (n,) int64                   T_i
``obs``        (Σ(T_i + 1), *O) float32     observations incl. each final one
``acts``       (ΣT_i, *A)                   executed actions (int64 or float32)
``labels``     (ΣT_i, *A)                   expert-intended actions
``rews``       (ΣT_i,) float32              rewards
``terminated`` (n,) bool                    episode ended by termination
``truncated``  (n,) bool                    episode ended by the time limit
``states``     (Σ(T_i + 1), S) float64      optional simulator states (``--record-states``)
=============  ===========================  =============================================

The ``env_id`` a file records is data, not consent: ``recorded_env`` never lets it choose a
module to import (a ``module:Env-vN`` id must be named by the user).
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from alice_il import __version__
from alice_il.data.rollout import Noise, rollout
from alice_il.envs import get_state, make, supports_state
from alice_il.experts.digest import expert_digest
from alice_il.types import ConfigError, DataError, Trajectory, check_range, check_trajectories
from alice_il.utils import atomic_path, data_dir, load_json, regular_file, stable_hash

FORMAT = "alice-il-demos"
VERSION = 1
#: Most trajectories one request may collect (``RunConfig.demos``, ``--n``).
MAX_DEMOS = 100_000


def save_demos(path: str | Path, trajs: list[Trajectory], meta: dict[str, Any] | None = None) -> Path:
    path = Path(path)
    if not trajs:
        raise DataError("refusing to save an empty demonstration set")
    has_states = all(tr.states is not None for tr in trajs)
    # the format tags come last: caller metadata (e.g. a cache key) can never overwrite them
    m = {**(meta or {}), "format": FORMAT, "version": VERSION, "alice_il": __version__, "n": len(trajs)}
    arrays: dict[str, np.ndarray] = {
        "meta": np.array(json.dumps(m, sort_keys=True, default=str)),
        "lengths": np.array([len(tr) for tr in trajs], dtype=np.int64),
        "obs": np.concatenate([tr.obs for tr in trajs]),
        "acts": np.concatenate([tr.acts for tr in trajs]),
        "labels": np.concatenate([tr.labels for tr in trajs]),
        "rews": np.concatenate([tr.rews for tr in trajs]),
        "terminated": np.array([tr.terminated for tr in trajs]),
        "truncated": np.array([tr.truncated for tr in trajs]),
    }
    if has_states:
        arrays["states"] = np.concatenate([tr.states for tr in trajs])  # type: ignore[misc]
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)  # type: ignore[arg-type]
    return path


def recorded_env(meta: dict[str, Any], where: str, given: str | None = None, flag: str = "--env ") -> str:
    """The env of demonstrations whose metadata is ``meta``: ``given`` (the env the user names),
    else the env id the data records. A recorded ``module:Env-vN`` id is refused: making it would
    import ``module``, and a data file never chooses code to run, so the user names such an env
    (``flag``). Raises ``ConfigError`` naming the fix."""
    if given:
        return given
    env_id = meta.get("env_id")
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError(f"{where} records no env id; pass {flag}ENV, the env the demonstrations were recorded on")
    if ":" in env_id:
        raise ConfigError(
            f"{where} records env {env_id!r}, and making it would import module {env_id.split(':', 1)[0]!r}; "
            f"alice-il never imports a module a data file names: pass {flag}{env_id} explicitly if you trust "
            "that module (or name the env the demonstrations were recorded on)"
        )
    return env_id


def _corrupt(path: Path, why: str) -> DataError:
    return DataError(
        f"{path} is not a valid {FORMAT} file ({why}); re-collect it with `alice-il demos collect`"
    )


#: Largest total uncompressed size of a demonstration file (from its zip headers), checked
#: before anything is read: a small archive must not inflate into gigabytes.
MAX_BYTES = 1 << 30
_ARRAYS = ("meta", "lengths", "obs", "acts", "labels", "rews", "terminated", "truncated", "states")


def _check_archive(path: Path) -> None:
    """Refuse a file that is not a zip, inflates beyond ``MAX_BYTES``, or holds an array whose
    ``.npy`` header claims more data than its zip entry carries."""
    if not zipfile.is_zipfile(path):
        raise _corrupt(path, "not a zip (.npz) archive")
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            total = sum(i.file_size for i in infos)
            if total > MAX_BYTES:
                raise DataError(
                    f"{path} inflates to {total:,} bytes, above the {MAX_BYTES:,}-byte limit "
                    "(alice_il.data.demos.MAX_BYTES); split the demonstrations or raise the limit"
                )
            for info in infos:
                with zf.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read(f)
                if math.prod(shape) * dtype.itemsize > info.file_size:
                    raise _corrupt(path, f"array {info.filename} claims shape {shape} but holds {info.file_size} bytes")
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        if isinstance(e, DataError):
            raise
        raise _corrupt(path, f"unreadable: {e}") from e


def _check_layout(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Array kinds and lengths agree with ``lengths`` (before any trajectory is cut out)."""
    lengths = arrays["lengths"]
    if lengths.ndim != 1 or lengths.dtype.kind not in "iu":
        raise _corrupt(path, f"lengths must be a 1-d integer array, got dtype {lengths.dtype} and shape {lengths.shape}")
    n = len(lengths)
    if n == 0:
        raise DataError(f"{path} holds zero trajectories; collect at least one demonstration")
    if lengths.min() < 1:
        raise _corrupt(path, f"trajectory {int(np.argmin(lengths))} has length {int(lengths.min())}; every length must be >= 1")
    steps = int(lengths.sum())
    want = {"obs": steps + n, "acts": steps, "labels": steps, "rews": steps, "terminated": n, "truncated": n}
    if "states" in arrays:
        want["states"] = steps + n
    for k, rows in want.items():
        a = arrays[k]
        if a.ndim < 1 or len(a) != rows:
            raise _corrupt(path, f"array lengths disagree with the recorded trajectory lengths: {k} has "
                                 f"{len(a) if a.ndim else 0} rows, the lengths imply {rows}")
    if arrays["labels"].shape != arrays["acts"].shape:
        raise _corrupt(path, f"labels shape {arrays['labels'].shape} != acts shape {arrays['acts'].shape}")
    for k in ("terminated", "truncated"):
        if arrays[k].ndim != 1 or arrays[k].dtype.kind != "b":
            raise _corrupt(path, f"{k} must be a 1-d bool array, got dtype {arrays[k].dtype} and shape {arrays[k].shape}")


def split_trajectories(path: str | Path, lengths: np.ndarray, obs: np.ndarray, acts: np.ndarray, labels: np.ndarray,
                       rews: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                       states: np.ndarray | None) -> list[Trajectory]:
    """Cut concatenated per-step arrays into trajectories of the given ``lengths`` (T steps: T + 1
    observations and states, T actions, labels and rewards); a bad trajectory is a ``DataError``
    naming ``path`` and its index."""
    trajs = []
    o = a = 0
    for i, T in enumerate(lengths.tolist()):
        try:
            trajs.append(Trajectory(
                obs=obs[o : o + T + 1], acts=acts[a : a + T], labels=labels[a : a + T], rews=rews[a : a + T],
                terminated=bool(terminated[i]), truncated=bool(truncated[i]),
                states=None if states is None else states[o : o + T + 1],
            ))
        except DataError as e:
            raise DataError(f"{path}: trajectory {i}: {e}") from e
        o += T + 1
        a += T
    return trajs


def load_demos(path: str | Path, space: Any = None) -> tuple[list[Trajectory], dict[str, Any]]:
    """Load and validate a demonstration file; returns (trajectories, metadata).

    Checked before use: the archive (a zip within ``MAX_BYTES``, no pickle), the format tags,
    the layout (lengths, array kinds and row counts), every trajectory (``Trajectory``: finite,
    consistent) and, given the env's ``space`` (``envs.space_of``), that observations and actions
    fit that env (``types.check_trajectories``). Every problem is one ``DataError``.
    """
    path = regular_file(path, "demonstration file", DataError)
    if not path.exists():
        raise DataError(f"no demonstration file at {path}")
    if not path.is_file():
        raise DataError(f"{path} is not a file; pass a demonstration .npz written by `alice-il demos collect`")
    _check_archive(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k in _ARRAYS}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise _corrupt(path, f"unreadable: {e}") from e
    try:
        meta = load_json(str(arrays["meta"]))
    except (KeyError, ValueError) as e:
        raise _corrupt(path, f"missing or bad metadata: {e}") from None
    if not isinstance(meta, dict):
        raise _corrupt(path, "missing or bad metadata")
    if meta.get("format") != FORMAT:
        raise _corrupt(path, f"format is {meta.get('format')!r}")
    version = meta.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise _corrupt(path, f"format version is {version!r}")
    if version > VERSION:
        raise DataError(f"{path} has format version {meta['version']}; this alice-il reads up to {VERSION}: upgrade alice-il")
    missing = {"lengths", "obs", "acts", "labels", "rews", "terminated", "truncated"} - set(arrays)
    if missing:
        raise _corrupt(path, f"missing arrays {sorted(missing)}")
    _check_layout(path, arrays)
    trajs = split_trajectories(path, arrays["lengths"], arrays["obs"], arrays["acts"], arrays["labels"], arrays["rews"],
                               arrays["terminated"], arrays["truncated"], arrays.get("states"))
    if space is not None:
        check_trajectories(trajs, space, where=str(path))
    return trajs, meta


def collect_demos(
    env_id: str,
    expert: Any,
    n: int,
    *,
    seed: int,
    noise: Noise | None = None,
    record_states: bool | None = None,
    env_kwargs: dict[str, Any] | None = None,
    cache: bool = True,
    progress: bool = False,
    start_scale: float = 1.0,
) -> list[Trajectory]:
    """N expert trajectories (seeded; optionally noisy), cached under the data folder by a hash
    of everything that produced them (the expert by its content digest), so the same request
    returns bit-identical data.

    ``start_scale`` < 1 starts every episode from a restricted initial-state region: the seeded
    reset state s is replaced by s̄ + start_scale·(s − s̄), s̄ the mean reset state
    (``restricted_start``; needs a simulator state).

    ``record_states``: ``None`` (default) records simulator states exactly when the env supports
    them (``alice_il.envs.supports_state``), so one demonstration set serves BC and ALICE alike;
    ``True`` requires them (``SimulatorError`` up front if the env has none); ``False`` skips them.
    """
    noise = noise or Noise()
    check_range("collect_demos n", n, 1, MAX_DEMOS, integer=True)
    check_range("collect_demos seed", seed, 0, integer=True)
    check_range("noise eps", noise.eps, 0, 1)
    check_range("noise sigma", noise.sigma, 0, 1)
    record_states = resolve_record_states(env_id, env_kwargs, record_states)
    key = {
        "env_id": env_id,
        "env_kwargs": env_kwargs or {},
        "expert": expert_digest(expert) or getattr(expert, "id", repr(expert)),
        "n": n,
        "seed": seed,
        "noise": asdict(noise),
        "record_states": record_states,
        "format_version": VERSION,
        **({"start_scale": start_scale} if start_scale != 1.0 else {}),
    }
    path = data_dir() / "demos" / f"{env_id.replace(':', '_').replace('/', '_')}-{stable_hash(key)}.npz"
    if cache and path.exists():
        try:
            return load_demos(path)[0]
        except DataError:
            pass  # a corrupt cache entry is regenerated
    start = restricted_start(env_id, env_kwargs or {}, seed, start_scale) if start_scale != 1.0 else None
    trajs = rollout(
        env_id, expert, n, seed=seed, env_kwargs=env_kwargs, noise=noise,
        record_states=record_states, progress=progress, desc=f"demos {env_id}", start=start,
    )
    if cache:
        save_demos(path, trajs, key)
    return trajs


_MEAN_RESET: dict[str, np.ndarray] = {}


def mean_reset_state(env_id: str, env_kwargs: dict[str, Any], n: int = 256) -> np.ndarray:
    """The mean simulator state over ``n`` seeded resets (seeds 0..n−1), cached per env and knobs."""
    key = repr((env_id, sorted(env_kwargs.items())))
    if key not in _MEAN_RESET:
        env = make(env_id, **env_kwargs)
        try:
            states = []
            for i in range(n):
                env.reset(seed=i)
                states.append(get_state(env))
        finally:
            env.close()
        _MEAN_RESET[key] = np.mean(states, axis=0)
    return _MEAN_RESET[key]


def restricted_start(env_id: str, env_kwargs: dict[str, Any], seed: int, scale: float) -> Any:
    """A roll-out ``start`` function: episode i begins from its seeded reset state pulled towards
    the mean reset state, s̄ + scale·(s − s̄)."""
    mean = mean_reset_state(env_id, env_kwargs)
    env = make(env_id, **env_kwargs)

    def start(i: int) -> tuple[np.ndarray, int]:
        env.reset(seed=seed + i)
        return mean + scale * (get_state(env) - mean), 0

    return start


def resolve_record_states(env_id: str, env_kwargs: dict[str, Any] | None, record_states: bool | None) -> bool:
    """``None`` -> whether the env has a simulator state; ``True`` on an env without one raises."""
    if record_states is False:
        return False
    env = make(env_id, **(env_kwargs or {}))
    try:
        has = supports_state(env)
    finally:
        env.close()
    if record_states and not has:
        get_state(env)  # raises the SimulatorError that explains what the env lacks
    return has


def summarize(trajs: list[Trajectory], meta: dict[str, Any]) -> str:
    lens = np.array([len(tr) for tr in trajs])
    rets = np.array([tr.ret for tr in trajs])
    noisy = float(np.mean(np.concatenate([np.any((tr.acts != tr.labels).reshape(len(tr), -1), axis=1) for tr in trajs])))
    lines = [
        f"format      {meta.get('format')} v{meta.get('version')}",
        f"env         {meta.get('env_id', '?')}  {meta.get('env_kwargs') or ''}",
        f"expert      {meta.get('expert', '?')}",
        f"noise       {meta.get('noise', {})}",
        f"seed        {meta.get('seed', '?')}",
        f"trajectories {len(trajs)}, steps {int(lens.sum())} (length {lens.mean():.1f} ± {lens.std():.1f}, min {lens.min()}, max {lens.max()})",
        f"return      {rets.mean():.2f} ± {rets.std():.2f} (min {rets.min():.2f}, max {rets.max():.2f})",
        f"obs shape   {trajs[0].obs.shape[1:]}, actions {'discrete' if trajs[0].discrete else 'continuous ' + str(trajs[0].acts.shape[1:])}",
        f"noisy steps {noisy:.3f} (executed action != expert label)",
        f"sim states  {'yes, dim ' + str(trajs[0].states.shape[1]) if trajs[0].states is not None else 'no'}",
        f"terminated  {sum(tr.terminated for tr in trajs)}, truncated {sum(tr.truncated for tr in trajs)}",
    ]
    if meta.get("labels_from") is not None:  # an imported dataset: "actions" when its source had no expert labels
        lines.insert(8, f"labels from {meta['labels_from']}")
    return "\n".join(lines)
