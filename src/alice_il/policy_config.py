"""The learner class, ``PolicyConfig`` (re-exported as ``alice_il.policies.PolicyConfig``).

It lives outside ``alice_il.policies`` because that package imports torch: the command line
checks a learner's view and head against an env (``experiments.validate.check_learner``) before
torch is imported, so a bad ``--hide`` is refused in a second.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from alice_il.envs import Space

#: The action heads (``alice_il.policies.heads``).
HEADS = ("categorical", "deterministic", "gaussian")
#: The hidden layers' activations (``alice_il.policies.ACTIVATIONS`` holds their functions).
ACTIVATION_NAMES = ("relu", "tanh")


@dataclass(frozen=True)
class PolicyConfig:
    """The learner class. ``hidden=()`` is a linear policy."""

    hidden: tuple[int, ...] = (64,)
    activation: str = "relu"
    head: str = "auto"  # auto: categorical for discrete, deterministic for continuous
    history: int = 0
    hide: tuple[int, ...] = ()

    def resolved(self, space: Space) -> PolicyConfig:
        head = self.head
        if head == "auto":
            head = "categorical" if space.discrete else "deterministic"
        if head not in HEADS:
            raise ValueError(f"unknown head {head!r}; choose one of {HEADS}")
        if (head == "categorical") != space.discrete:
            raise ValueError(f"head {head!r} does not fit a {'discrete' if space.discrete else 'continuous'} action space")
        if self.activation not in ACTIVATION_NAMES:
            raise ValueError(f"unknown activation {self.activation!r}; choose one of {sorted(ACTIVATION_NAMES)}")
        bad = [i for i in self.hide if not 0 <= i < space.obs_shape[0]]
        if bad:
            raise ValueError(f"hide indices {bad} out of range for observations of size {space.obs_shape[0]}")
        return replace(self, head=head, hidden=tuple(self.hidden), hide=tuple(sorted(set(self.hide))))
