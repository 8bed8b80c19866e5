"""Expert training: RL-Zoo recipes, the trainer, and the SBX (JAX) backend.

* ``recipes``: ``RECIPES`` (what trained each shipped expert), ``CANDIDATES`` and
  ``resolve_recipe``;
* ``train``: ``train_expert`` (SB3 or SBX from a recipe, export, evaluation, the cache),
  ``export_model`` and resume checkpoints;
* ``_sbx``: SBX learners, pickle-free checkpoints and export; it needs the ``train`` extra
  (``pip install 'alice-il[train]'``).

Nothing here runs when an expert is loaded or a row is made: ``alice_il.experts.train_expert``
imports the trainer on its first call, and no row's code digest covers this package (a row
names its expert by the weights' digest). Committed resume checkpoints live outside the
package, in the ``resume/experts/`` folder of a source checkout.
"""
