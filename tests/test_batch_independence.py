"""A seed's row is the same whether the seed runs alone, in a batch, or unbatched.

Rows are bit-identical in every result field (returns, mismatch, held-out error, selection
info...): only timing fields may differ. Covers every registered algorithm on a small
Goldilocks CartPole cell (velocity hidden, noisy demonstrator: a chaotic roll-out, where any
floating-point difference in training shows up in the returns), and continuous actions.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from alice_il.experiments.config import RunConfig
from alice_il.experiments.runner import run_cell

#: row fields that record how long things took or how the work was grouped, not what was computed
TIMING = {"wall_s", "group_train_s", "group_size"}

BASE = RunConfig(env="CartPole-v1", hide=(1,), noise=0.3, demos=4, steps=300, eval_episodes=4, heldout=2, hidden=(16,))
SMALL = {
    "dagger": {"rounds": 2, "episodes": 2},
    "alice-cov": {"iterations": 1, "episodes": 3},
    "alice-fail": {"iterations": 1, "episodes": 3, "steps": 20},
    "alice-cov-fail": {"iterations": 1, "episodes": 3, "steps": 20},
}
CASES = [
    ("expert", {}), ("random", {}), ("bc", {}), ("bc-h", {}),
    ("dagger", SMALL["dagger"]),
    ("dagger", {**SMALL["dagger"], "warm_start": False}),
    ("alice-cov", SMALL["alice-cov"]),
    ("alice-cov", {"variant": "forward", "episodes": 3, "steps_per_t": 5, "horizon": 30}),
    ("alice-cov", {**SMALL["alice-cov"], "alpha_grid": [0.0, 0.5, 1.0]}),  # per-seed α selection, every candidate evaluated
    ("alice", {**SMALL["alice-cov"], "forward_candidate": False}),  # revision 3: the same α selection
    # the recommended default (revision 4): the forward candidate, trained on the seeds the coverage
    # gate leaves open (here 0 and 3; 1, 2 and 4 are gated), so alone, pair and batch train different subsets
    ("alice", {**SMALL["alice-cov"],
               "forward_options": {"episodes": 3, "steps_per_t": 5, "horizon": 30}}),
    ("alice-fail", SMALL["alice-fail"]),
    ("alice-fail", {"variant": "forward", "episodes": 3, "steps_per_t": 3}),
    ("alice-fail", {**SMALL["alice-fail"], "adversary_every": 3, "bc_weight": 0.5, "batch_size": 64}),
    ("alice-fail", {**SMALL["alice-fail"], "adversary": "state-action"}),
    ("alice-cov-fail", SMALL["alice-cov-fail"]),
    ("alice-cov-fail", {"variant": "forward", "episodes": 3, "steps_per_t": 3, "window": 2}),
]


def results(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in TIMING}


@pytest.mark.parametrize("algo, params", CASES, ids=[f"{a}-{i}" for i, (a, _) in enumerate(CASES)])
def test_alone_batched_and_unbatched_rows_are_identical(algo: str, params: dict[str, Any]) -> None:
    cfg = replace(BASE, algo=algo, params=params, max_steps=60 if "fail" in algo else None)
    batched = run_cell(cfg, [0, 1, 2, 3, 4], progress=False)
    alone = run_cell(cfg, [3], progress=False)
    pair = run_cell(cfg, [4, 3], progress=False)
    assert results(alone[0]) == results(batched[3])
    assert results(pair[1]) == results(batched[3])
    assert results(pair[0]) == results(batched[4])


@pytest.mark.parametrize("algo, params", [
    ("bc", {}),
    ("alice-fail", {"iterations": 1, "episodes": 2, "steps": 10, "action_samples": 3}),
    ("alice-fail", {"iterations": 1, "episodes": 2, "steps": 10, "action_samples": 3, "target_kl": 0.01}),
    ("alice-cov-fail", {"iterations": 1, "episodes": 2, "steps": 10, "action_samples": 3, "resample_every": 4}),
    ("alice-cov-fail", {"variant": "forward", "episodes": 2, "steps_per_t": 2, "action_samples": 3, "window": 2}),
], ids=["bc", "fail", "fail-target-kl", "cov-fail", "cov-fail-forward"])
def test_continuous_actions_rows_are_batch_independent(algo: str, params: dict[str, Any]) -> None:
    cfg = RunConfig(env="Pendulum-v1", algo=algo, demos=3, steps=200, eval_episodes=2, heldout=1, hidden=(16,),
                    max_steps=40, params=params)
    batched = run_cell(cfg, [0, 1, 2], progress=False)
    alone = run_cell(cfg, [2], progress=False)
    assert results(alone[0]) == results(batched[2])
