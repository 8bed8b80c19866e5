"""ALICE — Aggregate Losses to Imitate Cached Experts (the paper's section 4): two schedules ×
three losses, and the recommended default.

**Schedules** (each written once, taking a loss object):

* ``iterative``: the paper's Algorithm 1 — a BC start, then roll-out → loss → refit, and an
  iterate selected per seed (``IterativeLoss``: ``start``, ``visit``, ``refit``, ``result``).
* ``forward``: its non-stationary form — one policy per time step, trained forward in t
  (``ForwardLoss``: ``start``, ``stage``, ``result``).

**Losses** (one object per schedule each):

* ``cov`` / ``cov_stages``: Loss 1, the ratio-weighted BC loss (``cov_result``: ALICE-Cov's
  selection, α grid, coverage gate and refit on every demonstration).
* ``fail``: Loss 2, next-state moment matching against an MMD adversary.
* ``cov_fail``: Loss 3, the ratio-weighted per-state IPM.
* ``fail_base``: what the two FAIL losses share on each schedule (each overrides its rows).

**Registered algorithms** (config, one train function, the registration): ``alice_cov``,
``alice_fail``, ``alice_cov_fail`` and ``alice`` (the recommended default: its candidates, its
criterion and the coverage gate). They import no torch at module level (their params are checked
before torch is imported): the losses and schedules are imported in ``train``, and the ratio's
settings (``RatioConfig``, ``CovConfig``) live in ``ratio_config``.

**Building blocks**: ``losses`` (per-row losses: ``base``, ``cov``), ``ratio`` (ratio inputs,
ratio → weights), ``fail_loss`` (the FAIL objectives and payoffs), ``fail_score`` (the expert's
embeddings, the on-policy MMD²), ``fail_fit`` (rows, minibatches, the training step),
``fail_seed`` (per-seed state, roll-ins, the BC start, selection), ``mmd`` (the adversary's
feature maps and witnesses), ``nextstate`` (one-step next states through the simulator).
"""
