"""**ALICE**, the recommended default: ALICE-Cov iterative (the paper's Algorithm 1) with α chosen
per seed by validation from {0, 0.5, 1}, zero expert queries, the same configuration for every task.

Why this one (docs/alice-cov.md, "The recommended default"): in the regime benchmark no ALICE
variant at a fixed setting won on every task, and the two that won most (ALICE-Cov forward,
ALICE-Cov-FAIL) lost heavily to BC somewhere (forward −101 on Goldilocks CartPole, ALICE-FAIL −37
on Goldilocks MountainCar). The paper's own prescription — tune α on validation, with α = 0 (BC's
weights) among the candidates — is the only one with a fallback to BC built in: each seed keeps
the candidate whose returned iterate has the lowest importance-weighted held-out loss (the
criterion of ``alice_il.algorithms.alice.iterative``), which needs neither the reward nor an
expert query. The rule was fixed before the confirmation seeds were run.
"""

from __future__ import annotations

from dataclasses import dataclass

from alice_il.algorithms.alice.iterative import IterativeConfig, train_alice_cov_iterative
from alice_il.algorithms.api import Trained, TrainInputs, TrainResult, algorithm


@dataclass(frozen=True)
class AliceConfig(IterativeConfig):
    """ALICE-Cov iterative settings with ``alpha_grid`` set: every seed picks its α by validation."""

    alpha_grid: tuple[float, ...] | None = (0.0, 0.5, 1.0)
    """Candidate α values (α = 0 is BC's weighting, the fallback); the seed's criterion picks one."""


def _needs(cfg: AliceConfig) -> frozenset[str]:
    return frozenset({"demos", "sim_state"} if cfg.ratio_on == "state" else {"demos"})


@algorithm("alice", config=AliceConfig, needs={"demos"}, needs_for=_needs,
           no_state_hint="use --param ratio_on=obs (a density ratio on observations)", val_fraction=0.2)
def train(task: TrainInputs, cfg: AliceConfig) -> TrainResult:
    """ALICE (recommended default): ALICE-Cov iterative with α ∈ {0, 0.5, 1} picked per seed by validation."""
    res = train_alice_cov_iterative(task.demos, task.env_id, task.space, cfg, task.seeds, env_kwargs=task.env_kwargs,
                                    progress=task.progress)
    for p in res.policies:
        p.info["algo"] = "alice"
    also = res.also_evaluate or [{} for _ in res.policies]
    return TrainResult([Trained(p, dict(info), dict(a)) for p, info, a in zip(res.policies, res.info, also)],
                       res.history)
