"""ALICE-FAIL (Loss 2): match the learner's next-state distribution through the simulator to the
expert's, from a BC start, with a closed-form MMD adversary (the paper's section 4;
docs/algorithms/alice-fail.md). Never queries the expert; needs simulator states in the
demonstrations. Two variants (the ``variant`` param): ``iterative`` (``iterative.py``, a stationary
policy, the iterate selected by on-policy MMD²) and ``forward`` (``forward.py``, one policy per
time step); the loss on each is ``fail.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from alice_il.algorithms.api import TrainInputs, TrainResult, algorithm
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.sections import iterates

if TYPE_CHECKING:
    from alice_il.envs import Space

# The losses and the training loops (torch) are imported where they are used: this module and its
# configs import without torch, so the command line checks a run's params before torch is imported.

VARIANTS = ("iterative", "forward")
ADVERSARIES = ("state", "state-action")
FAIL_SELECTIONS = ("mmd", "mmd-guarded", "last")
#: Said when an env without a simulator state is refused (ALICE-FAIL's and ALICE-Cov-FAIL's hint).
NO_STATE_HINT = "bc, bc-h, dagger and alice-cov with --param ratio_on=obs run on any env"


@dataclass(frozen=True)
class FailSettings:
    """What ALICE-FAIL and ALICE-Cov-FAIL share: the schedule, the refits and the adversary, the
    unit ball of an RBF-kernel RKHS (random Fourier features of next simulator states, standardised
    by the expert's next states); the objective is the MMD itself (the IPM, the paper's)."""

    variant: str = "iterative"
    """iterative (stationary policy, Algorithm 1) | forward (one policy per time step)."""
    iterations: int = 4
    """Iterative: N refits after the BC start; iterates 0..N are rolled out and scored."""
    episodes: int = 25
    """Learner roll-in episodes per iteration and seed (forward: roll-ins advanced in lock-step)."""
    steps: int = 2000
    """Iterative: gradient steps of each warm-started refit."""
    steps_per_t: int = 50
    """Forward: gradient steps of each per-step fit (full batch: all roll-ins alive at t)."""
    batch_size: int = 512
    """Learner rows per member per update (all rows when fewer)."""
    lr: float | None = None
    """Adam learning rate of the FAIL refits; None: 1e-3 for discrete actions, 1e-4 for continuous
    ones (at 1e-3 the continuous update leaves its trust region and degrades the BC start on every
    MuJoCo task measured; 1e-4 helps on Hopper and is kept or neutral on HalfCheetah)."""
    n_features: int = 128
    """RFF dimension D (D/2 frequencies, cos and sin): more features, a closer kernel approximation."""
    bandwidth: float = 0.0
    """RBF bandwidth σ in standardised units; 0 = median heuristic on the expert's next states."""
    selection: str | None = None
    """Iterative: which iterate to return — mmd (lowest on-policy MMD² to the demos) | mmd-guarded
    (the same among the start and the iterates whose MMD² is below the start's in at least 95% of
    1,000 resamples of their roll-out episodes: keep the start unless the evidence is clear) | last.
    None: mmd for discrete actions, mmd-guarded for continuous ones."""
    bc: BCConfig = field(default_factory=BCConfig)
    """The learner class and the BC start's optimisation settings (set by the caller)."""

    def check(self) -> None:
        from alice_il.types import check_choice, check_range

        check_choice("variant", self.variant, VARIANTS)
        if self.selection is not None:
            check_choice("selection", self.selection, FAIL_SELECTIONS)
        for key, number, lo, hi in (("iterations", self.iterations, 0, 1000), ("episodes", self.episodes, 1, 100_000),
                                    ("steps", self.steps, 0, 100_000_000), ("steps_per_t", self.steps_per_t, 1, 100_000_000),
                                    ("batch_size", self.batch_size, 2, 1_000_000)):
            check_range(key, number, lo, hi, integer=True)
        check_range("n_features", self.n_features, 2, 100_000, integer=True)
        if self.n_features % 2:
            raise ValueError(f"n_features must be an even number >= 2, got {self.n_features}")
        if self.lr is not None:
            check_range("lr", self.lr, 0, None, lo_open=True)
        check_range("bandwidth", self.bandwidth, 0, None)

    def learning_rate(self, space: Space) -> float:
        """The refits' Adam learning rate for actions in ``space`` (``lr``'s None rule)."""
        if self.lr is not None:
            return self.lr
        return 1e-3 if space.discrete else 1e-4

    def selection_rule(self, space: Space) -> str:
        """The iterate selection for actions in ``space`` (``selection``'s None rule)."""
        if self.selection is not None:
            return self.selection
        return "mmd" if space.discrete else "mmd-guarded"


@dataclass(frozen=True)
class FAILConfig(FailSettings):
    """ALICE-FAIL settings: ``FailSettings`` and what the adversary compares."""

    adversary: str = "state"
    """What the adversary sees: state (f(s'), the paper's) | state-action (f(s', a'), a' the policy's
    next action, the paper's footnote; iterative ALICE-FAIL, discrete actions)."""

    def check(self) -> None:
        from alice_il.types import check_choice

        FailSettings.check(self)
        check_choice("adversary", self.adversary, ADVERSARIES)
        if self.adversary == "state-action" and self.variant != "iterative":
            raise ValueError("adversary='state-action' needs a stationary policy (the learner's next action comes from "
                             "the same π): use variant='iterative', or adversary='state' with variant='forward'")


@algorithm("alice-fail", config=FAILConfig, needs={"demos", "sim_state"}, no_state_hint=NO_STATE_HINT, smoke_params={"iterations": 1, "episodes": 3, "steps": 20}, report_sections=(iterates,))
def train(task: TrainInputs, cfg: FAILConfig) -> TrainResult:
    """ALICE-FAIL (Loss 2): match the learner's next-state distribution to the expert's, from a BC start."""
    from alice_il.algorithms.alice.fail import FailLoss, FailSteps
    from alice_il.algorithms.alice.fail_seed import run_fail, stochastic
    from alice_il.algorithms.alice.forward import forward
    from alice_il.algorithms.alice.iterative import iterative

    cfg = stochastic(task, cfg)
    if cfg.adversary == "state-action" and not task.space.discrete:
        raise ValueError("adversary='state-action' is implemented for discrete actions (iterative ALICE-FAIL "
                         "enumerates a and a'); use adversary='state' for continuous actions")
    if cfg.variant == "forward":
        return run_fail(task, cfg, "alice-fail", lambda t, start: forward(t, FailSteps(t, cfg, start), "alice-fail forward"))
    return run_fail(task, cfg, "alice-fail", lambda t, start: iterative(t, FailLoss(t, cfg, start), "alice-fail iterative"))
