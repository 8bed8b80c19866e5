"""The package's algorithms, name → module, in the order the report lists them
(``api.load_builtin`` imports the modules; each registers its names). Adding a built-in algorithm
is its module and its line here. The names are known without importing a module (torch), so an
unknown ``--algo`` is refused in a second (``api.check_name``). This list changes no row's numbers
(a row's code digest covers its own algorithm's module), so ``experiments.provenance`` leaves it
out of every digest.
"""

ALGORITHMS = {
    "expert": "alice_il.algorithms.baselines",
    "random": "alice_il.algorithms.baselines",
    "bc": "alice_il.algorithms.bc",
    "bc-h": "alice_il.algorithms.bc",
    "dagger": "alice_il.algorithms.dagger",
    "dart": "alice_il.algorithms.dart",
    "alice-cov": "alice_il.algorithms.alice.alice_cov",
    "alice": "alice_il.algorithms.alice.alice",
    "alice-fail": "alice_il.algorithms.alice.alice_fail",
    "alice-cov-fail": "alice_il.algorithms.alice.alice_cov_fail",
    "gail": "alice_il.algorithms.gail",
    "sqil": "alice_il.algorithms.sqil",
    "airl": "alice_il.algorithms.airl",
    "reset-irl": "alice_il.algorithms.reset_irl",
    "iq-learn": "alice_il.algorithms.iq_learn",
}

#: The modules of ``ALGORITHMS``, in its order.
BUILTIN = tuple(dict.fromkeys(ALGORITHMS.values()))
