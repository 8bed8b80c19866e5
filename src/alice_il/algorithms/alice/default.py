"""**ALICE**, the recommended default: ALICE-Cov iterative (the paper's Algorithm 1) with α chosen
per seed by validation from {0, 0.5, 1}, refits from scratch, and a coverage gate; zero expert
queries, the same configuration for every task.

Why this one (docs/alice-cov.md, "The recommended default"): in the regime benchmark no ALICE
variant at a fixed setting won on every task, and the ones that won most lost heavily to BC
somewhere. The paper's own prescription — tune α on validation, α = 0 (BC's weights) among the
candidates — is the only one with a fallback to BC built in: each seed keeps the candidate whose
returned iterate has the lowest importance-weighted held-out loss, which needs neither the reward
nor an expert query. On the calibration seeds two more settings were needed for that fallback to
hold: refits from the BC start's initialisation (``warm_start = False``: with uniform weights every
iterate is then the BC start, so α = 0 is BC), and the coverage gate (``min_coverage = 0.5``: when
the demonstrations do not cover the BC start's own states — the Hard regime, where the theory
says reweighting cannot help and the held-out criterion is blind — the seed returns the BC start).
Revision 3 (``refit_all = True``, after the first confirmation block): the 20% of trajectories
held out for the choice cost the returned policy data — on the Easy yellow light even α = 0
seeds returned a BC fitted on 80% of the demonstrations, below the library's BC — so the chosen
candidate is fitted again on all of them (α = 0 or the gate: exactly the library's BC).
"""

from __future__ import annotations

from dataclasses import dataclass

from alice_il.algorithms.alice.cov import needs, train_result
from alice_il.algorithms.alice.iterative import IterativeConfig, train_alice_cov_iterative
from alice_il.algorithms.api import TrainInputs, TrainResult, algorithm


@dataclass(frozen=True)
class AliceConfig(IterativeConfig):
    """ALICE-Cov iterative settings with α by validation, refits from scratch and the coverage gate."""

    alpha_grid: tuple[float, ...] | None = (0.0, 0.5, 1.0)
    """Candidate α values (α = 0 is BC's weighting, the fallback); the seed's criterion picks one."""
    warm_start: bool = False
    """Refits start from the BC start's initialisation (with uniform weights: the BC start itself)."""
    min_coverage: float = 0.5
    """Below this coverage of the BC start's roll-out states by the demonstrations: the BC start."""
    refit_all: bool = True
    """The chosen candidate fitted again on all demonstrations (the BC start: the library's BC)."""


@algorithm("alice", config=AliceConfig, needs={"demos"}, needs_for=needs,
           no_state_hint="use --param ratio_on=obs (a density ratio on observations)", val_fraction=0.2)
def train(task: TrainInputs, cfg: AliceConfig) -> TrainResult:
    """ALICE (recommended default): ALICE-Cov iterative, α ∈ {0, 0.5, 1} by validation, BC where uncovered,
    the choice refitted on all demonstrations."""
    res = train_alice_cov_iterative(task.demos, task.env_id, task.space, cfg, task.seeds, env_kwargs=task.env_kwargs,
                                    progress=task.progress)
    for p in res.policies:
        p.info["algo"] = "alice"
    return train_result(res)
