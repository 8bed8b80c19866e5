"""The density ratio's settings (``RatioConfig``, and ``CovConfig`` of ALICE-Cov's variants and
ALICE), apart from the ratio functions (``ratio.py``, torch) so that the algorithms' params are
checked without importing torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

RATIO_ON = ("state", "obs")
#: The ratio estimators' names: ``alice_il.density.ESTIMATORS``' keys (a test checks that they agree).
RATIOS = ("logistic", "mlp", "rulsif")


@dataclass(frozen=True)
class RatioConfig:
    """The density ratio's settings (ALICE-Cov-FAIL's; ``CovConfig`` adds its input and normalisation)."""

    alpha: float = 1.0
    """Tempering exponent: weights ∝ r̂**alpha (0 = BC, 1 = the full correction)."""
    ratio: str = "logistic"
    """Ratio estimator: logistic (on degree-2 polynomial features) | mlp | rulsif (``alice_il.density``)."""
    clip: float | None = 20.0
    """Cap on max(w) / mean(w) (``density.weights``); None = no clipping."""

    def check(self) -> None:
        from alice_il.types import check_range

        check_range("alpha", self.alpha, 0, None)
        if self.clip is not None:
            check_range("clip", self.clip, 1, None, fix="it is relative to the mean weight (or None: no clipping)")
        if self.ratio not in RATIOS:  # make_estimator's refusal, without importing the estimators (torch)
            raise ValueError(f"unknown ratio estimator {self.ratio!r}; valid: {', '.join(sorted(RATIOS))}")

    def estimator_options(self, seed: int) -> dict[str, Any]:
        """The estimator's keyword options: degree-2 polynomial features for "logistic", the fit's
        seed for "mlp"."""
        if self.ratio == "logistic":
            return {"features": "poly2"}
        return {"seed": int(seed)} if self.ratio == "mlp" else {}


@dataclass(frozen=True)
class CovConfig(RatioConfig):
    """Density-ratio and weighting settings shared by ALICE-Cov's iterative and forward variants."""

    ratio_on: str = "state"
    """Ratio input: "state" (simulator state, the default) or "obs" (learner's masked observation:
    a weight that is a function of the policy's input cannot change its best action there)."""
    self_normalize: bool = True
    """Rescale each fit's weights to mean 1 over the member's expert rows."""

    def check(self) -> None:
        from alice_il.types import check_choice

        check_choice("ratio_on", self.ratio_on, RATIO_ON)
        RatioConfig.check(self)
