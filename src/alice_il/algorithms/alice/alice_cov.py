"""ALICE-Cov (Loss 1): BC reweighted by the learner/expert density ratio r̂(s)^α, never querying
the expert. Two variants, chosen by the ``variant`` param: ``iterative`` (the paper's Algorithm 1,
a stationary policy; ``iterative.py`` with the loss in ``cov.py``) and ``forward`` (one policy per
time step; ``forward.py`` with the loss in ``cov_stages.py``). docs/algorithms/alice-cov.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from alice_il.algorithms.alice.ratio_config import CovConfig
from alice_il.algorithms.api import TrainInputs, TrainResult, algorithm
from alice_il.algorithms.bc import BCConfig, held_out_bc
from alice_il.algorithms.sections import iterates

# The losses and the training loops (torch) are imported where they are used: this module and its
# configs import without torch, so the command line checks a run's params before torch is imported.

SELECTIONS = ("val-weighted", "val", "return", "last")
ALPHA_SELECTIONS = ("val-weighted", "return")


@dataclass(frozen=True)
class IterativeConfig(CovConfig):
    """ALICE-Cov iterative settings (plus the shared ``CovConfig`` ratio settings)."""

    iterations: int = 4
    """N: weighted refits after the BC start (iterates 0..N are scored)."""
    episodes: int = 10
    """Learner roll-out episodes per iteration and seed (the sample of d_π̂ⁱ)."""
    warm_start: bool = True
    """Refit from the previous iterate (True) or from the BC start's initialisation (False: each
    refit is a fresh fit of the aggregated weighted loss, so with uniform weights — α = 0, or a
    ratio that is flat on the expert rows — every iterate is the BC start bit for bit)."""
    selection: str = "val-weighted"
    """Which iterate to return: val-weighted (the lowest held-out loss weighted by the iterate's own
    ratio: no reward) | val (the lowest unweighted held-out loss) | return (the highest roll-out
    return: reward access) | last."""
    min_coverage: float = 0.0
    """Coverage gate (0: off): when less than this fraction of the BC start's roll-out states lie
    within the demonstrations' support (``alice_il.density.support.coverage`` of the ratio inputs,
    the support radius set by the seed's held-out expert rows), the seed returns the BC start —
    the Hard regime, where reweighting the expert's samples cannot supply what they never cover."""
    alpha_grid: tuple[float, ...] | None = None
    """Candidate α values, increasing, the first 0 (BC's weights): one run per candidate and seed,
    each seed returns the candidate chosen by ``alpha_selection``. None: the single ``alpha``."""
    alpha_eval: float = 1.0
    """With ``alpha_grid``: the criterion weighs held-out rows by r̂**alpha_eval of each candidate's
    own roll-outs (the same weighting, clip and self-normalisation for every candidate)."""
    alpha_selection: str = "val-weighted"
    """With ``alpha_grid``: "val-weighted" (no reward: the lowest criterion) or "return" (a
    diagnostic with reward access: the highest roll-out return of the candidate's iterate)."""
    refit_all: bool = False
    """After the selection, fit the chosen iterate's weighted loss again on *all* the seed's
    demonstrations, the held-out ones included (select on validation, then train on everything):
    the BC start — chosen, or returned by the coverage gate — becomes the library's BC bit for bit,
    an iterate i ≥ 1 a fresh fit of its aggregated weights on every row. Needs ``warm_start = False``."""
    bc: BCConfig = field(default_factory=held_out_bc)
    """The learner class, the optimisation settings and the validation split (set by the run;
    20% of the demonstration trajectories held out for the selection rules)."""

    def check(self) -> None:
        from alice_il.types import check_choice, check_range

        super().check()
        check_choice("selection", self.selection, SELECTIONS)
        check_range("iterations", self.iterations, 0, 1000, integer=True)
        check_range("episodes", self.episodes, 1, 100_000, integer=True)
        check_range("alpha_eval", self.alpha_eval, 0, None)
        check_range("min_coverage", self.min_coverage, 0, 1)
        if self.min_coverage > 0 and self.bc.val_fraction <= 0:
            raise ValueError(f"min_coverage = {self.min_coverage} sets the support radius from held-out demonstrations, "
                             "but val_fraction is 0: set val_fraction > 0 (e.g. 0.2) or min_coverage = 0")
        check_choice("alpha_selection", self.alpha_selection, ALPHA_SELECTIONS)
        if self.refit_all and self.warm_start:
            raise ValueError("refit_all fits the chosen iterate's weighted loss again from scratch on all demonstrations; "
                             "it needs warm_start = false (or set refit_all = false)")
        if self.bc.val_fraction <= 0 and (self.selection.startswith("val") or
                                          (self.alpha_grid is not None and self.alpha_selection == "val-weighted")):
            raise ValueError(f"selection {self.selection!r} (and alpha_selection with alpha_grid) picks by a held-out loss "
                             "on demonstrations, but val_fraction is 0: set val_fraction > 0 (e.g. 0.2, ALICE-Cov's "
                             "default) or selection='last'")
        g = self.alpha_grid
        if g is not None:
            if len(g) < 2 or g[0] != 0 or any(not (math.isfinite(a) and b > a) for a, b in zip(g, g[1:])):
                raise ValueError(f"alpha_grid must be at least 2 increasing values starting at 0 (α = 0: BC's weights, "
                                 f"the fallback), e.g. [0.0, 0.25, 0.5, 1.0]; got {list(g)}")
            if not math.isfinite(g[-1]):
                raise ValueError(f"alpha_grid values must be finite; got {list(g)}")
            if self.alpha != 1.0:
                raise ValueError(f"alpha = {self.alpha} and alpha_grid exclude each other: leave alpha at its default "
                                 "(the grid's candidates replace it)")

    @property
    def alphas(self) -> tuple[float, ...]:
        """The candidate α values: ``alpha_grid``, or the single ``alpha``."""
        return self.alpha_grid if self.alpha_grid is not None else (self.alpha,)


@dataclass(frozen=True)
class ForwardConfig(CovConfig):
    """ALICE-Cov forward settings (plus the shared ``CovConfig`` ratio settings)."""

    episodes: int = 20
    """Learner roll-in episodes per seed (the sample of d_π̂^t)."""
    window: int = 5
    """Steps t−w … t+w feed the fit and the ratio of step t."""
    block: int = 10
    """Steps fitted together per stage (1 = exact forward training)."""
    steps_per_t: int = 100
    """Gradient steps of each warm-started per-step fit (few: the warm start is the prior)."""
    eval_every: int = 100
    """Validation / checkpoint interval of the per-step fits."""
    horizon: int | None = None
    """T: number of per-step policies (None: the longest demonstration)."""
    min_learner: int = 10
    """Fewer learner states than this in a step's window: uniform weights at that step."""
    bc: BCConfig = field(default_factory=held_out_bc)
    """The learner class, the optimisation settings (of the BC start) and the validation split."""

    def check(self) -> None:
        from alice_il.types import check_range

        super().check()
        check_range("episodes", self.episodes, 1, 100_000, integer=True)
        check_range("window", self.window, 0, 100_000, integer=True)
        check_range("block", self.block, 1, 100_000, integer=True)
        check_range("steps_per_t", self.steps_per_t, 1, 100_000_000, integer=True)
        check_range("eval_every", self.eval_every, 1, None, integer=True)
        check_range("min_learner", self.min_learner, 0, None, integer=True)
        if self.horizon is not None:
            check_range("horizon", self.horizon, 1, 1_000_000, integer=True)


def needs(cfg: Any) -> frozenset[str]:
    state = isinstance(cfg, ForwardConfig) or cfg.ratio_on == "state"  # forward restores roll-in checkpoints
    return frozenset({"demos", "sim_state"} if state else {"demos"})


@algorithm("alice-cov", config=IterativeConfig, needs={"demos"}, needs_for=needs,
           variants={"iterative": IterativeConfig, "forward": ForwardConfig},
           no_state_hint="use the iterative variant with --param ratio_on=obs (a density ratio on observations)",
           val_fraction=0.2, smoke_params={"iterations": 1, "episodes": 3}, report_sections=(iterates,))
def train(task: TrainInputs, cfg: IterativeConfig | ForwardConfig) -> TrainResult:
    """ALICE-Cov: BC reweighted by the learner/expert density ratio r̂(s)^α, never querying the expert."""
    from alice_il.algorithms.alice.cov import CovLoss
    from alice_il.algorithms.alice.cov_stages import CovStages
    from alice_il.algorithms.alice.forward import forward
    from alice_il.algorithms.alice.iterative import iterative

    if isinstance(cfg, ForwardConfig):
        return forward(task, CovStages(task, cfg), "alice-cov forward")
    return iterative(task, CovLoss(task, cfg), "alice-cov iterative")
