"""Report sections that several algorithms contribute (``Spec.report_sections``), and what a
section reads of the report.

A section is a function of the report's ``Analysis`` (the rows grouped into configurations,
``alice_il.experiments.groups``) that returns Markdown lines, empty when no row carries what it
shows. It reads the analysis through the ``Analysis`` and ``Group`` protocols below (the
algorithms sit below the report and do not import it) and its statistics from ``alice_il.stats``.

* ``iterates``: for the iterative methods that record ``iterate_returns`` (the ALICE family),
  where the iterates went from the start to the returned policy.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

# alice_il.stats (SciPy) is imported where a section is drawn: the algorithms that register these
# sections import this module, and their params are checked without SciPy or torch.


class Group(Protocol):
    """One configuration's rows (one per seed), as a section reads it."""

    rows: list[dict[str, Any]]

    @property
    def seeds(self) -> list[int]: ...

    def vals(self, key: str) -> np.ndarray:
        """``key`` of every row (NaN where missing)."""

    def by_seed(self, key: str) -> dict[int, float]:
        """Seed → the finite ``key`` values."""


class Analysis(Protocol):
    """The rows grouped into configurations, as a section reads it."""

    def scopes(self) -> Sequence[Sequence[Group]]:
        """Settings: configurations that differ only in the algorithm and its params."""

    def baseline(self, scope: Sequence[Group]) -> Group | None:
        """The setting's baseline configuration (BC)."""

    def labels(self, g: Group) -> list[str]:
        """The table cells that name a configuration (``header``'s first columns)."""

    def header(self, *cols: str) -> list[str]:
        """A table's header lines: the naming columns, then ``cols``."""


def iterate_stats(g: Group) -> dict[str, Any] | None:
    """Seed means of an iterative configuration's ``iterate_returns`` (its own training roll-outs):
    the start (iterate 0), the mean over iterates, the best iterate; and how often the selection
    returned the start or the best-returning iterate. None without ``iterate_returns``."""
    lists = [(r, v) for r in g.rows if isinstance(r.get("iterate_returns"), list)
             for v in [[float(x) for x in r["iterate_returns"] if x is not None]] if v]
    if not lists:
        return None
    sel = [(int(r["selected_iterate"]), v) for r, v in lists
           if isinstance(r.get("selected_iterate"), int) and 0 <= r["selected_iterate"] < len(v)
           and r.get("candidate") != "forward"]  # alice's forward candidate is not one of the iterates
    return {"n": len(lists), "start": float(np.mean([v[0] for _, v in lists])),
            "mean": float(np.mean([np.mean(v) for _, v in lists])), "best": float(np.mean([max(v) for _, v in lists])),
            "below_start": sum(v[0] > np.mean(v[1:]) for _, v in lists if len(v) > 1),
            "sel_start": sum(s == 0 for s, _ in sel), "sel_best": sum(v[s] >= max(v) for s, v in sel), "n_sel": len(sel)}


def iterates(an: Analysis) -> list[str]:
    """Per iterative configuration: where its iterates went from its start, beside BC and the returned policy."""
    from alice_il.stats import fmt, nanmean

    lines = []
    for scope in an.scopes():
        base = an.baseline(scope)
        for g in scope:
            st = iterate_stats(g)
            if st is None:
                continue
            sel = (f"{st['sel_start']}/{st['n_sel']}", f"{st['sel_best']}/{st['n_sel']}") if st["n_sel"] else ("—", "—")
            bc = base.by_seed("return_mean") if base else {}
            bc_common = [bc[s] for s in g.seeds if s in bc]  # BC on this configuration's seeds, as the paired table
            lines.append("| " + " | ".join([
                *an.labels(g), str(st["n"]), fmt(float(np.mean(bc_common))) if bc_common else "—",
                fmt(st["start"]), fmt(st["mean"]), fmt(st["best"]), fmt(nanmean(g.vals("return_mean"))),
                f"{st['below_start']}/{st['n']}", *sel]) + " |")
    if not lines:
        return []
    return (["", "## Iterates: from the start to the returned policy", "",
             "*For each configuration whose rows record `iterate_returns` (the roll-out return of each iterate on the "
             "algorithm's own training roll-outs; iterate 0 = its start): the seed means of the start, of the mean over "
             "iterates and of the best iterate; beside them BC's (on the configuration's seeds) and the configuration's "
             "evaluation return (a different, "
             "larger sample: compare the two kinds of column with care). Later iterates below the start: seeds on which "
             "the start beat the mean of the later iterates. Returned the start / the best: seeds on which the selection "
             "returned iterate 0 / an iterate with the highest roll-out return (seeds whose returned policy is not an "
             "iterate, `alice`'s forward candidate, are left out of these two counts).*", ""]
            + an.header("seeds", "BC (evaluation)", "start (iterate 0)", "mean over iterates", "best iterate",
                        "returned (evaluation)", "later iterates below the start", "returned the start",
                        "returned the best") + lines)
