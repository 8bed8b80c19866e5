"""A seed's row is the same whether the seed runs alone, in a batch of any size, or unbatched.

Rows are bit-identical in every result field (returns, mismatch, held-out error, selection
info...): only timing fields may differ. Rows alone can hide a difference (a greedy policy's
return survives a last-bit change in its weights), so every comparison here also compares a
digest of the weights of every policy the runner evaluates.

The axes swept: group sizes (1, 2, several, the seed in every position), every benchmark preset
(its learner, view and standardisation), every standardisation mode on one-feature and
many-feature inputs, and every registered algorithm, plus variant cases of each algorithm.
"""

from __future__ import annotations

import hashlib
import itertools
from collections import defaultdict
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import torch

from alice_il.algorithms import api
from alice_il.experiments import runner
from alice_il.experiments.config import RunConfig, from_dict
from alice_il.experiments.presets import apply_preset, preset_names
from alice_il.experiments.runner import is_timing, run_cell
from alice_il.types import STANDARDIZE

#: the run seed under test and the groups it is run in: alone, a pair (first and last), several
SEED = 2
GROUPS = ([SEED], [SEED, 3], [3, SEED], [0, 1, SEED, 3, 4])

#: cheap params for every registered algorithm (a new algorithm must add its own: see
#: ``test_smoke_params_cover_the_registry``)
api.load_builtin()
#: every registered algorithm's own cheap params (``Spec.smoke_params``): a new algorithm is tested here
#: as soon as it registers
SMOKE: dict[str, dict[str, Any]] = {name: dict(spec.smoke_params or {}) for name, spec in api.REGISTRY.items()}


def results(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if not is_timing(k)}


def _tensors(policy: Any) -> list[np.ndarray]:
    """The arrays that define a learner policy: its model's parameters and its normaliser."""
    out: list[np.ndarray] = []
    for name in ("model", "sb3"):
        module = getattr(policy, name, None)
        if isinstance(module, torch.nn.Module):
            out += [v.detach().contiguous().numpy() for _, v in sorted(module.state_dict().items())]
    for name in ("mean", "std"):
        if isinstance(getattr(policy, name, None), np.ndarray):
            out.append(np.ascontiguousarray(getattr(policy, name)))
    learner = getattr(policy, "learner", None)  # a mixture's learner
    return out + (_tensors(learner) if learner is not None else [])


def weights_digest(policy: Any) -> str | None:
    arrays = _tensors(policy)
    if not arrays:
        return None
    h = hashlib.sha256()
    for a in arrays:
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@pytest.fixture
def evaluated(monkeypatch: pytest.MonkeyPatch) -> dict[int, list[str | None]]:
    """Digests of the weights of every policy the runner evaluates, by evaluation seed (in call order)."""
    seen: dict[int, list[str | None]] = defaultdict(list)
    evaluate = runner.evaluate

    def spy(policy: Any, *args: Any, seed: int, **kwargs: Any) -> Any:
        seen[int(seed)].append(weights_digest(policy))
        return evaluate(policy, *args, seed=seed, **kwargs)

    monkeypatch.setattr(runner, "evaluate", spy)
    return seen


def assert_batch_independent(cfg: RunConfig, evaluated: dict[int, list[str | None]],
                             groups: tuple[list[int], ...] = GROUPS, seed: int = SEED) -> None:
    """The row of ``seed`` and the weights of every policy evaluated for it are the same in every group."""
    rows, weights = [], []
    for group in groups:
        evaluated.clear()
        rows.append(results(run_cell(cfg, group, progress=False)[group.index(seed)]))
        weights.append(evaluated[runner.eval_seed(seed)])
    for group, row, w in zip(groups[1:], rows[1:], weights[1:]):
        where = f"seed {seed} alone vs in {group}"
        assert w == weights[0], f"{where}: the trained weights differ"
        diff = sorted(k for k in set(row) | set(rows[0]) if row.get(k) != rows[0].get(k))
        assert not diff, f"{where}: the rows differ in {diff}"


def preset_cfg(preset: str, algo: str = "bc", **over: Any) -> RunConfig:
    """A preset's cell at a smoke budget (its learner, view, standardisation and expert)."""
    d = {"preset": preset, "algo": algo, "demos": 2, "steps": 40, "eval_episodes": 2, "heldout": 1, "max_steps": 25,
         **over}
    return from_dict(RunConfig, apply_preset(d))


def test_every_builtin_algorithm_declares_smoke_params() -> None:
    missing = [name for name, spec in api.REGISTRY.items() if spec.smoke_params is None]
    assert not missing, f"built-in algorithms without smoke_params= in their registration: {missing}"


@pytest.mark.parametrize("preset", preset_names())
def test_every_preset_learner_is_batch_independent(preset: str, evaluated: dict[int, list[str | None]]) -> None:
    """BC on every benchmark preset's learner: one-feature views (mountaincar/goldilocks), history
    inputs, hidden observations, every preset's standardisation, MuJoCo's (512, 512) nets."""
    assert_batch_independent(preset_cfg(preset), evaluated)


@pytest.mark.parametrize("standardize", STANDARDIZE)
@pytest.mark.parametrize("env, hide", [("MountainCar-v0", (0,)), ("MountainCar-v0", ()), ("Pendulum-v1", (0, 1)),
                                       ("CartPole-v1", (1,))], ids=["1-feature", "2-features", "pendulum-1-feature",
                                                                    "3-features"])
def test_every_standardisation_mode_is_batch_independent(env: str, hide: tuple[int, ...], standardize: str,
                                                          evaluated: dict[int, list[str | None]]) -> None:
    cfg = RunConfig(env=env, algo="bc", hide=hide, noise=0.3, demos=2, steps=60, eval_episodes=2, heldout=1,
                    max_steps=30, standardize=standardize)
    assert_batch_independent(cfg, evaluated)


@pytest.mark.parametrize("algo", list(SMOKE))
@pytest.mark.parametrize("preset", ["mountaincar/goldilocks", "cartpole/hard", "yellow-light/goldilocks"])
def test_every_algorithm_is_batch_independent_on_presets(algo: str, preset: str,
                                                         evaluated: dict[int, list[str | None]]) -> None:
    """The whole registry on a one-feature preset, an unstandardised preset with a zero-spread start,
    and the scripted-expert env."""
    demos = max(3, api.REGISTRY[algo].min_demos)
    cfg = preset_cfg(preset, algo, demos=demos, steps=60, max_steps=30, params=SMOKE[algo])
    assert_batch_independent(cfg, evaluated, groups=(GROUPS[0], GROUPS[1], GROUPS[-1]))


# --- variants of each algorithm on a chaotic cell ----------------------------------------------------------------

BASE = RunConfig(env="CartPole-v1", hide=(1,), noise=0.3, demos=4, steps=300, eval_episodes=4, heldout=2, hidden=(16,))
SMALL = {k: SMOKE[k] for k in ("dagger", "alice-cov", "alice-fail", "alice-cov-fail")}
CASES = [
    ("dagger", {**SMALL["dagger"], "warm_start": False}),
    ("alice-cov", {"variant": "forward", "episodes": 3, "steps_per_t": 5, "horizon": 30}),
    ("alice-cov", {**SMALL["alice-cov"], "alpha_grid": [0.0, 0.5, 1.0]}),  # per-seed α selection, every candidate evaluated
    # alice's iterative candidate on its own: α by validation, refits from scratch, the gate, the refit on everything
    ("alice-cov", {**SMALL["alice-cov"], "alpha_grid": [0.0, 0.5, 1.0], "warm_start": False, "min_coverage": 0.5,
                   "refit_all": True}),
    # the default: the forward candidate, trained on the seeds the coverage gate leaves open (here
    # 0 and 3; 1, 2 and 4 are gated), so alone, pair and batch train different subsets
    ("alice", {**SMALL["alice-cov"], "forward_options": {"episodes": 3, "steps_per_t": 5, "horizon": 30}}),
    ("alice-fail", {"variant": "forward", "episodes": 3, "steps_per_t": 3}),
    ("alice-fail", {**SMALL["alice-fail"], "batch_size": 64}),
    ("alice-fail", {**SMALL["alice-fail"], "adversary": "state-action"}),
    ("alice-cov-fail", {"variant": "forward", "episodes": 3, "steps_per_t": 3, "window": 2}),
]


@pytest.mark.parametrize("algo, params", CASES, ids=[f"{a}-{i}" for i, (a, _) in enumerate(CASES)])
def test_variants_alone_batched_and_unbatched_are_identical(algo: str, params: dict[str, Any],
                                                            evaluated: dict[int, list[str | None]]) -> None:
    cfg = replace(BASE, algo=algo, params=params, max_steps=60 if "fail" in algo else None)
    assert_batch_independent(cfg, evaluated, groups=([3], [4, 3], [0, 1, 2, 3, 4]), seed=3)


@pytest.mark.parametrize("algo, params", [
    ("bc", {}),
    ("alice-fail", {"iterations": 1, "episodes": 2, "steps": 10}),
    ("alice-cov-fail", {"iterations": 1, "episodes": 2, "steps": 10}),
    ("alice-cov-fail", {"variant": "forward", "episodes": 2, "steps_per_t": 2, "window": 2}),
], ids=["bc", "fail", "cov-fail", "cov-fail-forward"])
def test_continuous_actions_rows_are_batch_independent(algo: str, params: dict[str, Any],
                                                       evaluated: dict[int, list[str | None]]) -> None:
    cfg = RunConfig(env="Pendulum-v1", algo=algo, demos=3, steps=200, eval_episodes=2, heldout=1, hidden=(16,),
                    max_steps=40, params=params)
    assert_batch_independent(cfg, evaluated, groups=([2], [0, 1, 2]))


def test_the_mountaincar_goldilocks_seed_of_the_report(evaluated: dict[int, list[str | None]]) -> None:
    """The case that was not batch-independent: mountaincar/goldilocks, BC, seed 2 alone against a pair."""
    cfg = preset_cfg("mountaincar/goldilocks", demos=5, steps=1000, eval_episodes=5, heldout=2, max_steps=None)
    assert_batch_independent(cfg, evaluated, groups=([2], [2, 3]))


def test_the_probe_sees_a_last_bit_change() -> None:
    """The weights digest tells apart two policies whose weights differ in one bit of one element."""
    from alice_il.envs import Space
    from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig

    space = Space((2,), True, 3, None, None)
    model = EnsembleMLP([2, 4, 3], 1, seeds=[0])
    pol = LearnerPolicy(PolicyConfig(), space, np.zeros(2, np.float32), np.ones(2, np.float32), model)
    before = weights_digest(pol)
    with torch.no_grad():
        w = model.weights[0]
        w[0, 0, 0] = float(np.nextafter(np.float32(w[0, 0, 0].item()), np.float32(np.inf)))
    assert weights_digest(pol) != before


@pytest.mark.parametrize("layer", ["bmm", "batched_layer"])
def test_a_members_product_does_not_depend_on_the_batch_size(layer: str) -> None:
    """Forward and backward of member 0's product, alone and in batches of 2 and 5, over shapes with
    size-1 dimensions (one feature, one row, one output, one time bucket) and transposed operands."""
    from alice_il.policies import _batched_layer, bmm

    def member0(S: int, M: int, K: int, N: int, transposed: bool) -> list[torch.Tensor]:
        g = torch.Generator().manual_seed(M * 10_000 + K * 100 + N)
        w = torch.randn(5, M, K, generator=g)[:S].clone().requires_grad_()
        h_full = torch.randn(5, N, K, generator=g).transpose(1, 2) if transposed else torch.randn(5, K, N, generator=g)
        h = h_full[:S].detach().requires_grad_()
        b = torch.randn(5, M, 1, generator=g)[:S].clone().requires_grad_()
        out = _batched_layer(h, w, b) if layer == "batched_layer" else bmm(w, h, b)
        out.backward(torch.randn(5, M, N, generator=g)[:S])
        return [t[0] for t in (out.detach(), w.grad, h.grad, b.grad) if t is not None]

    bad = []
    for M, K, N in itertools.product((1, 2, 7, 64), (1, 2, 8, 64), (1, 2, 5, 256)):
        for transposed in (False, True):
            ref = member0(5, M, K, N, transposed)
            bad += [(S, M, K, N, transposed) for S in (1, 2)
                    if not all(torch.equal(x, y) for x, y in zip(member0(S, M, K, N, transposed), ref))]
    assert not bad, f"a member's product depends on the batch size at (S, M, K, N, transposed) = {bad}"


def test_a_suite_split_into_jobs_of_k_seeds_stores_the_rows_of_one_job(tmp_path: Any, monkeypatch: Any) -> None:
    """``bench --seeds-per-job K`` (local backend, in this process): jobs of 1 and of 2 seeds give
    the rows of one job per cell, and the jobs are really split (the runner sees those groups)."""
    from alice_il.experiments.bench import run_suite
    from alice_il.experiments.store import Store

    suite = tmp_path / "split.toml"
    suite.write_text('description = "split"\nseeds = 3\n[defaults]\ndemos = 2\nsteps = 30\neval_episodes = 1\n'
                     'heldout = 1\nnoise = 0.2\n[[grid]]\nenv = "CartPole-v1"\nalgo = "bc"\nhidden = [[8], [16]]\n')
    groups: list[tuple[tuple[int, ...], list[int]]] = []
    real = runner.run_cell

    def spy(cfg: RunConfig, seeds: list[int], **kw: Any) -> Any:
        groups.append((cfg.hidden, list(seeds)))
        return real(cfg, seeds, **kw)

    monkeypatch.setattr(runner, "run_cell", spy)
    rows = {}
    for k in (None, 1, 2):
        monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / f"data-{k}"))
        store = Store()
        run_suite(str(suite), out=tmp_path / f"out-{k}", progress=False, workers=1, store=store, seeds_per_job=k)
        rows[k] = {(str(r["config"]["hidden"]), r["seed"]): r for r in store.rows("split")}
        store.close()
    assert len(rows[None]) == 6 and rows[1].keys() == rows[2].keys() == rows[None].keys()
    for k in (1, 2):
        assert {key: runner.same_results(r, rows[None][key]) for key, r in rows[k].items()} == dict.fromkeys(rows[k], [])
    assert sorted(g for h, g in groups if h == (8,)) == [[0], [0, 1], [0, 1, 2], [1], [2], [2]]


def test_an_algorithm_that_trains_member_by_member_is_registered_unbatched() -> None:
    """``Spec.batched`` is False exactly for the built-ins whose module calls ``member_by_member``
    (bench gives their seeds one job each)."""
    import inspect
    import sys

    calls = {n: "member_by_member(" in inspect.getsource(sys.modules[s.train.__module__]) for n, s in api.REGISTRY.items()}
    assert {n: not s.batched for n, s in api.REGISTRY.items()} == calls
    assert {"gail", "airl", "sqil", "iq-learn", "reset-irl"} <= {n for n, c in calls.items() if c}


def test_bench_splits_an_unbatched_cell_into_one_job_per_seed(tmp_path: Any, monkeypatch: Any) -> None:
    """A GAIL cell of 2 seeds runs as 2 jobs by default and as 1 with ``--seeds-per-job 2`` (a BC
    cell stays one job), and the rows are the same either way."""
    from alice_il.experiments.bench import run_suite
    from alice_il.experiments.store import Store

    gail = ", ".join(f"{k} = {v}" for k, v in SMOKE["gail"].items())
    suite = tmp_path / "unbatched.toml"
    suite.write_text('description = "unbatched"\nseeds = 2\n[defaults]\ndemos = 2\nsteps = 30\neval_episodes = 1\n'
                     'heldout = 1\n[[grid]]\nenv = "CartPole-v1"\nalgo = "bc"\n'
                     f'[[grid]]\nenv = "CartPole-v1"\nalgo = "gail"\nparams = {{ {gail} }}\n')
    groups: list[tuple[str, list[int]]] = []
    real = runner.run_cell

    def spy(cfg: RunConfig, seeds: list[int], **kw: Any) -> Any:
        groups.append((cfg.algo, list(seeds)))
        return real(cfg, seeds, **kw)

    monkeypatch.setattr(runner, "run_cell", spy)
    rows = {}
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    for k in (None, 2):
        store = Store(tmp_path / f"store-{k}.sqlite")
        run_suite(str(suite), out=tmp_path / f"out-{k}", progress=False, workers=1, store=store, seeds_per_job=k)
        rows[k] = {(r["algo"], r["seed"]): r for r in store.rows("unbatched")}
        store.close()
    assert groups == [("bc", [0, 1]), ("gail", [0]), ("gail", [1]), ("bc", [0, 1]), ("gail", [0, 1])]
    assert len(rows[None]) == 4 and rows[None].keys() == rows[2].keys()
    assert {key: runner.same_results(r, rows[2][key]) for key, r in rows[None].items()} == dict.fromkeys(rows[None], [])
