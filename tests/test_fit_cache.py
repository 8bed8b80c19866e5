"""The cache of fits (alice_il.algorithms.fit_cache): every determinant of a member's fit is in its
key, hits return what training returns bit for bit, damaged entries are misses, and the runner's
rows are the same with the cache off, cold and warm."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from alice_il.algorithms import fit_cache
from alice_il.algorithms.alice.losses import base, cov
from alice_il.algorithms.api import TrainResult
from alice_il.algorithms.fit import FitConfig, fit_policies
from alice_il.envs import Space
from alice_il.experiments import provenance
from alice_il.experiments.config import RunConfig
from alice_il.experiments.runner import is_timing, run_cell
from alice_il.policies import PolicyConfig
from alice_il.types import ConfigError
from alice_il.utils import data_root

SPACE = Space((4,), True, 2)
BOX = Space((4,), False, 1, np.array([-1.0], np.float32), np.array([1.0], np.float32))
FCFG = FitConfig(steps=20, eval_every=10, batch_size=8)


def _data(space: Space = SPACE) -> dict[str, Any]:
    """Three members' rows in one pool (25 training and 5 validation rows each), as fit_policies takes them."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(90, 4)).astype(np.float32)
    Y = (X[:, 0] > 0).astype(np.int64) if space.discrete else np.tanh(X[:, :1]).astype(np.float32)
    return {"X": X, "Y": Y, "train_idx": [np.arange(30 * m, 30 * m + 25) for m in range(3)],
            "val_idx": [np.arange(30 * m + 25, 30 * m + 30) for m in range(3)], "seeds": [0, 1, 2],
            "pcfg": PolicyConfig(hidden=(8,)), "space": space, "fcfg": FCFG}


def fit(kw: dict[str, Any]) -> TrainResult:
    return fit_policies(**kw, progress=False)


def assert_same(a: TrainResult, b: TrainResult) -> None:
    """The same policies (weights, normaliser, info), checkpoints and history."""
    assert len(a.policies) == len(b.policies)
    for p, q in zip(a.policies, b.policies):
        sp, sq = p.model.member_state(0), q.model.member_state(0)
        assert sp.keys() == sq.keys() and all(torch.equal(sp[k], sq[k]) for k in sp)
        np.testing.assert_array_equal(p.mean, q.mean)
        np.testing.assert_array_equal(p.std, q.std)
        assert p.info == q.info and p.cfg == q.cfg
    assert [m.info for m in a.members] == [m.info for m in b.members]  # best_val, best_step: values and types
    assert [[type(v) for v in m.info.values()] for m in a.members] == [[type(v) for v in m.info.values()] for m in b.members]
    assert a.history == b.history


@pytest.fixture
def cache(tmp_path: Path) -> Any:
    c = fit_cache.FitCache(tmp_path / "fits", "context")
    with fit_cache.using(c):
        yield c


def trained(kw: dict[str, Any]) -> int:
    """Members trained by one fit under the active cache."""
    return counted(kw)[1]


def counted(kw: dict[str, Any]) -> tuple[TrainResult, int]:
    before = fit_cache.STATS["trained"]
    res = fit(kw)
    return res, fit_cache.STATS["trained"] - before


def test_hits_are_bit_identical_and_only_misses_train(cache: Any) -> None:
    kw = _data()
    with fit_cache.using(None):
        off = fit(kw)
    cold, n = counted(kw)
    assert n == 3
    before = fit_cache.STATS["hits"]
    warm, n = counted(kw)
    assert n == 0 and fit_cache.STATS["hits"] - before == 3
    assert_same(cold, off)
    assert_same(warm, off)
    # members 2 and 1 are hits; a new seed on member 0's rows trains alone, as in an uncached fit
    part = {**kw, "train_idx": kw["train_idx"][::-1], "val_idx": kw["val_idx"][::-1], "seeds": [2, 1, 7]}
    got, n = counted(part)
    assert n == 1
    with fit_cache.using(None):
        assert_same(got, fit(part))


def test_a_repeated_member_trains_once(cache: Any) -> None:
    kw = _data()
    twice = {**kw, "train_idx": [kw["train_idx"][0]] * 2, "val_idx": [kw["val_idx"][0]] * 2, "seeds": [0, 0]}
    res, n = counted(twice)
    assert n == 1
    with fit_cache.using(None):
        assert_same(res, fit(twice))


def _bump(kw: dict[str, Any], name: str, row: int, col: int | None = None) -> dict[str, Any]:
    a = kw[name].copy()
    if col is None:
        a[row] = 1 - a[row]
    else:
        a[row, col] += 1.0
    return {**kw, name: a}


def _list(kw: dict[str, Any], name: str, value: Any) -> dict[str, Any]:
    return {**kw, name: [value, *kw[name][1:]]}


def _ones(kw: dict[str, Any]) -> dict[str, Any]:
    return {**kw, "weights": np.ones((3, len(kw["X"])), np.float32)}


def _weight(kw: dict[str, Any], row: int) -> dict[str, Any]:
    w = _ones(kw)["weights"]
    w[0, row] = 2.0
    return {**kw, "weights": w}


def _init(kw: dict[str, Any], seed: int) -> dict[str, Any]:
    with fit_cache.using(None):
        return {**kw, "init": fit({**kw, "seeds": [seed, 1, 2], "init": None}).policies}


TR0, VA0 = 3, 27  # a training and a validation row of member 0
#: name -> (the fit as cached, the same fit with one determinant changed, the members it changes)
DETERMINANTS: dict[str, tuple[Callable[[dict], dict], Callable[[dict], dict], list[int]]] = {
    "train features": (dict, lambda kw: _bump(kw, "X", TR0, 1), [0]),
    "train labels": (dict, lambda kw: _bump(kw, "Y", TR0), [0]),
    "train row order": (dict, lambda kw: _list(kw, "train_idx", kw["train_idx"][0][::-1]), [0]),
    "val features": (dict, lambda kw: _bump(kw, "X", VA0, 2), [0]),
    "val labels": (dict, lambda kw: _bump(kw, "Y", VA0), [0]),
    "val rows": (dict, lambda kw: _list(kw, "val_idx", kw["val_idx"][0][:-1]), [0]),
    "seed": (dict, lambda kw: _list(kw, "seeds", 9), [0]),
    "weights given": (dict, _ones, [0, 1, 2]),
    "train weights": (_ones, lambda kw: _weight(kw, TR0), [0]),
    "val weights": (_ones, lambda kw: _weight(kw, VA0), [0]),
    "policy hidden": (dict, lambda kw: {**kw, "pcfg": PolicyConfig(hidden=(9,))}, [0, 1, 2]),
    "policy activation": (dict, lambda kw: {**kw, "pcfg": PolicyConfig(hidden=(8,), activation="tanh")}, [0, 1, 2]),
    "space actions": (dict, lambda kw: {**kw, "space": Space((4,), True, 3)}, [0, 1, 2]),
    **{f"fit {f}": (dict, lambda kw, f=f, v=v: {**kw, "fcfg": replace(FCFG, **{f: v})}, [0, 1, 2])
       for f, v in [("lr", 2e-3), ("steps", 30), ("batch_size", 9), ("weight_decay", 1e-4), ("eval_every", 5),
                    ("standardize", "global"), ("checkpoint", "final")]},
    "loss": (dict, lambda kw: {**kw, "loss": cov(base(kw["pcfg"], kw["space"]))}, [0, 1, 2]),
    "loss's own config": (lambda kw: {**kw, "loss": base(kw["pcfg"], kw["space"])},
                          lambda kw: {**kw, "loss": base(PolicyConfig(hidden=(9,)), kw["space"])}, [0, 1, 2]),
    "warm start": (dict, lambda kw: _init(kw, 0), [0, 1, 2]),
    "warm start weights": (lambda kw: _init(kw, 0), lambda kw: _init(kw, 5), [0]),
}


@pytest.mark.parametrize("name", list(DETERMINANTS))
def test_each_determinant_misses_the_cache(cache: Any, name: str) -> None:
    make_base, change, changed = DETERMINANTS[name]
    kw = make_base(_data())
    fit(kw)
    before = fit_cache.STATS["hits"]
    assert trained(change(kw)) == len(changed), f"changing the {name} must miss for members {changed} only"
    assert fit_cache.STATS["hits"] - before == 3 - len(changed)


@pytest.mark.parametrize("change", [lambda kw: {**kw, "space": replace(BOX, high=np.array([2.0], np.float32))},
                                    lambda kw: {**kw, "pcfg": PolicyConfig(hidden=(8,), head="gaussian")}],
                         ids=["action bounds", "head"])
def test_continuous_determinants_miss_the_cache(cache: Any, change: Callable[[dict], dict]) -> None:
    kw = _data(BOX)
    fit(kw)
    assert trained(change(kw)) == 3


def test_code_platform_and_threads_miss_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path))
    monkeypatch.setenv("ALICE_IL_FIT_CACHE", "1")
    monkeypatch.setattr(provenance, "code_digest", lambda *a: "this-code")  # (the real one hashes the package)
    kw = _data()
    with fit_cache.using(provenance.fit_cache()):
        fit(kw)
        assert trained(kw) == 0
        threads = torch.get_num_threads()
        torch.set_num_threads(threads + 1)
        try:
            assert trained(kw) == 3
        finally:
            torch.set_num_threads(threads)
    here = provenance.platform_info()
    for name, value in [("code_digest", lambda *a: "another-code"), ("platform_info", lambda: {**here, "cpu": "another"})]:
        with monkeypatch.context() as m:
            m.setattr(provenance, name, value)
            with fit_cache.using(provenance.fit_cache()):
                assert trained(kw) == 3, f"another {name} must miss"


def test_an_unkeyed_loss_is_never_cached(cache: Any) -> None:
    inner = base(PolicyConfig(hidden=(8,)).resolved(SPACE), SPACE)
    kw = {**_data(), "loss": lambda o, y, w: inner(o, y, w)}
    assert trained(kw) == 0 and trained(kw) == 0  # trained outside the cache, nothing stored
    assert not list(cache.root.rglob("*.npz"))
    assert cov(kw["loss"]) is not None and not hasattr(cov(kw["loss"]), "key")


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "missing field", "other sizes", "foreign meta"])
def test_a_damaged_entry_is_a_miss_and_is_rewritten(cache: Any, damage: str) -> None:
    kw = {**_data(), "train_idx": _data()["train_idx"][:1], "val_idx": _data()["val_idx"][:1], "seeds": [0]}
    first = fit(kw)
    (entry,) = cache.root.rglob("*.npz")
    good = entry.read_bytes()
    if damage == "garbage":
        entry.write_bytes(b"not an npz")
    elif damage == "truncated":
        entry.write_bytes(good[: len(good) // 2])
    elif damage == "empty":
        entry.write_bytes(b"")
    else:
        with np.load(entry, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if not (damage == "missing field" and k == "best_val")}
        if damage == "other sizes":
            arrays["w0"] = np.zeros((1, 3, 4), np.float32)
        if damage == "foreign meta":
            arrays["meta"] = np.array('{"format": "alice-il-fit/1", "history": [{"loss": 1}], "info": {}}')
        with open(entry, "wb") as f:
            np.savez(f, **arrays)
    assert trained(kw) == 1
    again, n = counted(kw)  # rewritten: a hit again
    assert n == 0
    assert_same(again, first)


def test_the_variable_turns_the_cache_off_and_a_bad_value_is_refused(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path))
    monkeypatch.delenv("ALICE_IL_FIT_CACHE")
    monkeypatch.setattr(provenance, "code_digest", lambda *a: "this-code")
    on = provenance.fit_cache()
    assert on is not None and on.root == tmp_path.resolve() / "cache" / "fits"
    monkeypatch.setenv("ALICE_IL_FIT_CACHE", "0")
    assert provenance.fit_cache() is None
    monkeypatch.setenv("ALICE_IL_FIT_CACHE", "off")
    from alice_il.experiments.validate import check_env_vars

    with pytest.raises(ConfigError, match=r"^\$ALICE_IL_FIT_CACHE must be 1 .* or 0 .*, got 'off'; unset it"):
        check_env_vars()


def _rows(cells: list[RunConfig]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if not is_timing(k)} for c in cells for r in run_cell(c, [0, 1], progress=False)]


def test_cells_sharing_a_bc_start_give_the_same_rows_off_cold_and_warm(monkeypatch: pytest.MonkeyPatch) -> None:
    """alice-fail's BC start is the bc cell's fit: the second cell reads it, and a warm cache trains
    nothing; the rows are those of the cache off."""
    common = {"env": "CartPole-v1", "hide": (1,), "noise": 0.3, "demos": 3, "steps": 40, "eval_episodes": 1,
              "heldout": 1, "max_steps": 25, "hidden": (8,)}
    cells = [RunConfig(algo="bc", **common),
             RunConfig(algo="alice-fail", params={"iterations": 1, "episodes": 3, "steps": 20}, **common)]
    shutil.rmtree(data_root() / provenance.FIT_CACHE, ignore_errors=True)  # the session's data folder
    off = _rows(cells)
    monkeypatch.setenv("ALICE_IL_FIT_CACHE", "1")
    counts = []
    for _ in ("cold", "warm"):
        before = dict(fit_cache.STATS)
        assert _rows(cells) == off
        counts.append({k: fit_cache.STATS[k] - before[k] for k in before})
    cold, warm = counts
    assert cold["hits"] == 2  # alice-fail's BC start, both seeds
    assert warm["trained"] == 0 and warm["hits"] == cold["hits"] + cold["trained"]


def test_the_python_api_does_not_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import alice_il
    from alice_il.experts import load_expert

    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path))
    monkeypatch.setenv("ALICE_IL_FIT_CACHE", "1")
    demos = alice_il.collect_demos("CartPole-v1", load_expert(None, "CartPole-v1"), 2)
    alice_il.make_algorithm("bc", "CartPole-v1", learner={"steps": 20}).fit(demos)
    assert not (tmp_path / "cache" / "fits").exists()
