"""ALICE-Cov-FAIL (Loss 3): the density-ratio-weighted per-state IPM from the expert's states,
from a BC start (the paper's section 4; docs/algorithms/alice-cov-fail.md). Never queries the
expert; needs simulator states in the demonstrations. Two variants (the ``variant`` param):
``iterative`` (``iterative.py``, Algorithm 1 with Loss 3) and ``forward`` (``forward.py``, one
policy per step); the loss on each is ``cov_fail.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from alice_il.algorithms.alice.alice_fail import NO_STATE_HINT, FailSettings
from alice_il.algorithms.alice.ratio_config import RatioConfig
from alice_il.algorithms.api import TrainInputs, TrainResult, algorithm
from alice_il.algorithms.sections import iterates

# The losses and the training loops (torch) are imported where they are used: this module and its
# config import without torch, so the command line checks a run's params before torch is imported.


@dataclass(frozen=True)
class CovFAILConfig(FailSettings, RatioConfig):
    """ALICE-Cov-FAIL settings: ``FailSettings`` (the adversary sees next states; the objective is the
    per-state IPM ℓ_ipm of Loss 3) plus the density ratio's (``RatioConfig``: ``alpha``, ``ratio``,
    ``clip``), on simulator states and self-normalised."""

    window: int = 5
    """Forward: steps t−w … t+w feed step t's fit (expert rows) and ratio (expert rows and roll-in states)."""

    ratio_on: ClassVar[str] = "state"
    self_normalize: ClassVar[bool] = True

    def check(self) -> None:
        from alice_il.types import check_range

        FailSettings.check(self)
        RatioConfig.check(self)
        check_range("window", self.window, 0, 100_000, integer=True)


@algorithm("alice-cov-fail", config=CovFAILConfig, needs={"demos", "sim_state"}, no_state_hint=NO_STATE_HINT, smoke_params={"iterations": 1, "episodes": 3, "steps": 20}, report_sections=(iterates,))
def train(task: TrainInputs, cfg: CovFAILConfig) -> TrainResult:
    """ALICE-Cov-FAIL (Loss 3): the ratio-weighted per-state IPM from the expert's states, from a BC start."""
    from alice_il.algorithms.alice.cov_fail import CovFailLoss, CovFailSteps
    from alice_il.algorithms.alice.fail_seed import run_fail, stochastic
    from alice_il.algorithms.alice.forward import forward
    from alice_il.algorithms.alice.iterative import iterative

    cfg = stochastic(task, cfg)
    if cfg.variant == "forward":
        return run_fail(task, cfg, "alice-cov-fail",
                        lambda t, start: forward(t, CovFailSteps(t, cfg, start), "alice-cov-fail forward"))
    return run_fail(task, cfg, "alice-cov-fail",
                    lambda t, start: iterative(t, CovFailLoss(t, cfg, start), "alice-cov-fail iterative"))
