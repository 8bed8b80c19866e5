"""The package's algorithm modules, in the order the report lists them (``api.load_builtin``
imports them; each registers itself). Adding a built-in algorithm is its module and one line here.
This list changes no row's numbers (a row's code digest covers its own algorithm's module), so
``experiments.provenance`` leaves it out of every digest.
"""

BUILTIN = (
    "alice_il.algorithms.baselines",
    "alice_il.algorithms.bc",
    "alice_il.algorithms.dagger",
    "alice_il.algorithms.dart",
    "alice_il.algorithms.alice.alice_cov",
    "alice_il.algorithms.alice.alice",
    "alice_il.algorithms.alice.alice_fail",
    "alice_il.algorithms.alice.alice_cov_fail",
    "alice_il.algorithms.gail",
    "alice_il.algorithms.sqil",
    "alice_il.algorithms.airl",
    "alice_il.algorithms.reset_irl",
    "alice_il.algorithms.iq_learn",
)
