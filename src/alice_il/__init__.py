"""alice-il: imitation learning under feedback-driven covariate shift (BC, DAgger, the ALICE family).

The object API (``alice_il.learn``) is here too, imported on first use so that ``import alice_il``
stays cheap: ``make_algorithm(name, env, ...).fit(demos)``, ``evaluate(policy, env)`` and
``collect_demos(env, expert, n)``.
"""

from typing import TYPE_CHECKING, Any

from alice_il.blas import pin_blas_kernel

pin_blas_kernel()  # before anything imports NumPy: one BLAS kernel on every x86-64 machine (alice_il/blas.py)

__version__ = "0.1.0"
__all__ = ["collect_demos", "evaluate", "make_algorithm"]

if TYPE_CHECKING:
    from alice_il.learn import collect_demos, evaluate, make_algorithm


def __getattr__(name: str) -> Any:
    if name in __all__:
        from alice_il import learn

        return getattr(learn, name)
    raise AttributeError(f"module 'alice_il' has no attribute {name!r}")
