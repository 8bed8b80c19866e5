"""Reports: a Markdown report, a CSV and PNG plots from results rows (``docs/guides/reports.md``).

``markdown`` assembles the report from its parts, each in one module:

* **the rows grouped into configurations** (``experiments.groups``): one group per run config
  minus the seed (``params`` compared key by key), so a sweep over ``steps`` × ``lr`` gives one
  table row per (steps, lr) with its own seed count; every config field that varies gets a CSV
  column, and a Markdown column unless the env / setting / demos / algo columns already tell the
  configurations apart. The roles — the baseline (BC), the reference (DAgger), the normalisation
  anchors (the expert, random) — come from the registry (``Spec.role``), not from names.
* **the statistics** (``alice_il.stats``): 95% CIs of the mean over seeds — BCa bootstrap
  (``scipy.stats.bootstrap``) with ≥ 5 seeds (a Student t interval if BCa fails), the t interval
  below that, a warning for every group with fewer than 5 seeds; paired comparisons against the
  baseline; gap closed = (algo − BC) / (DAgger − BC) against the setting's reference; IQM with a
  stratified bootstrap CI and performance profiles over tasks, as in rliable (Agarwal et al.).
* **the tables** (``experiments.tables``): what was run (generated from the rows: seeds, budget,
  what varies, what is held constant, the interval methods), the results per configuration, the
  regimes at a glance, the paired comparisons, gap closed, the aggregates and the list of plots.
* **the algorithms' own sections** (``Spec.report_sections``), after gap closed: those of every
  registered algorithm with rows here, in registry order, each section once.
* **the plots** (``experiments.plots``): bars per setting, mismatch against demonstrations,
  learning curves of iterative algorithms and the performance profile.

The CSV (``write_csv``) and the ``alice-il results`` queries (``flatten``, ``columns``,
``matches``, ``results_table``) are here too.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from alice_il.experiments.groups import (
    ABSENT,
    Analysis,
    Group,
    algo_label,
    by_seed,
    config_id,
    flat_config,
    group,
    seeds_text,
    setting,
    show,
)
from alice_il.experiments.groups import algo_order as _algo_order
from alice_il.experiments.header import what_was_run
from alice_il.experiments.plots import curve as _curve
from alice_il.experiments.plots import curve_keys, plot
from alice_il.experiments.tables import (
    ABOUT,
    GLANCE,
    RESULTS,
    WHAT_WAS_RUN,
    aggregates,
    comparisons,
    gaps,
    pivot,
    plots_section,
    results,
)
from alice_il.stats import (
    CI,
    LEVEL,
    METHOD_TEXT,
    MIN_SEEDS,
    N_RESAMPLES,
    bootstrap_ci,
    fmt,
    gap_closed,
    interval,
    iqm,
    iqm_ci,
    paired,
    performance_profile,
    std,
    stratified_bootstrap,
    t_interval,
)
from alice_il.utils import atomic_write_text

_seeds_text = seeds_text  # the name published.py imports

__all__ = [
    "ABOUT", "CI", "CSV_FIELDS", "GLANCE", "LEVEL", "METHOD_TEXT", "MIN_SEEDS", "N_RESAMPLES", "RESULTS", "WHAT_WAS_RUN",
    "Analysis", "Group", "_algo_order", "_curve", "_seeds_text", "algo_label", "bootstrap_ci", "columns", "config_id",
    "csv_fields", "curve_keys", "flat_config", "flatten", "gap_closed", "group", "interval", "iqm", "iqm_ci",
    "markdown", "matches", "paired_vs", "performance_profile", "pivot", "plot", "results_table", "setting", "std",
    "stratified_bootstrap", "summary", "t_interval", "what_was_run", "write_csv",
]

CSV_FIELDS = [
    "env", "preset", "algo", "seed", "demos", "noise", "hide", "history", "hidden", "max_steps",
    "return_mean", "return_std", "expert_return_mean", "random_return_mean", "normalized_score",
    "mismatch", "mismatch_mse", "action_distance", "heldout_error", "expert_queries", "ess", "wall_s", "version",
    "params",
]


# -- the report --------------------------------------------------------------------------------------


def markdown(rows: list[dict[str, Any]], title: str, description: str = "", wall_s: float | None = None) -> str:
    """The report of ``rows``: the header, the suite's own description, then every section (module docstring)."""
    an = Analysis(rows)
    out = [f"# {title}", ""]
    if not an.groups:
        return "\n".join(out + [description, "", "No rows."]) + "\n"
    out += what_was_run(an, wall_s)
    if description:
        out += ["", ABOUT, "", "*As written in the suite file; the settings actually run are listed above.*",
                "", description.strip()]
    out += results(an)
    out += pivot(an)
    out += comparisons(an)
    out += gaps(an)
    for section in algorithm_sections(an):
        out += section(an)
    out += aggregates(an)
    out += plots_section(an)
    return "\n".join(out) + "\n"


def algorithm_sections(an: Analysis) -> list[Callable[[Any], list[str]]]:
    """The report sections of the registered algorithms with rows in ``an`` (``Spec.report_sections``),
    in registry order, each section once (several algorithms may share one)."""
    from alice_il.algorithms import api

    api.load_builtin()
    present = sorted({g.algo for g in an.groups if g.algo in api.REGISTRY}, key=api.order)
    out: list[Callable[[Any], list[str]]] = []
    for name in present:
        out += [s for s in api.REGISTRY[name].report_sections if s not in out]
    return out


def summary(report: str) -> str:
    """A report's compact form, for a terminal: its title, the notes ``bench`` adds to the suite's
    description (stale rows, a partial report, failed jobs: their first line), and its "Regimes at a
    glance" table — or, in a report without one (one setting or one algorithm), its "Results per
    configuration" table. A report with neither (no rows) is returned whole."""
    sections: dict[str, list[str]] = {"": []}
    heading = ""
    for line in report.rstrip("\n").split("\n"):
        if line.startswith("## "):
            heading = line
            sections[heading] = []
        sections[heading].append(line)
    table = next((lines for h, lines in sections.items() if h.startswith(GLANCE)), sections.get(RESULTS))
    if table is None:
        return report
    notes = [line + (" (listed in the full report)" if line.endswith(":") else "")
             for line in sections.get(ABOUT, []) if line.startswith("**")]
    title = [line for line in sections[""] if line]
    return "\n".join([*title, "", *(notes + [""] if notes else []), *table]).rstrip() + "\n"


def paired_vs(rows_a: list[dict[str, Any]], rows_b: list[dict[str, Any]], key: str = "return_mean") -> dict[str, Any] | None:
    """``stats.paired`` of two configurations' rows: a − b of ``key`` on the seeds both have."""
    return paired(by_seed(rows_a, key), by_seed(rows_b, key))


# -- querying (Store.to_dataframe, alice-il results) ------------------------------------------------


def flatten(row: dict[str, Any]) -> dict[str, Any]:
    """One flat dict per stored row: its config fields (``params.KEY`` for the algorithm's params,
    the config's values — e.g. ``history`` = 0 for bc-h, whose learner reads 1 previous action),
    then the row's own fields (metrics, provenance, per-algorithm info); lists and dicts stay
    as they are."""
    cfg = flat_config(row)
    out: dict[str, Any] = {k: cfg[k] for k in ("env", "preset", "algo") if k in cfg}
    out["seed"] = row.get("seed", (row.get("config") or {}).get("seed"))
    out.update(cfg)
    out["config_id"] = config_id(row)
    for k, v in row.items():
        if k not in ("config", "params") and k not in out:
            out[k] = v
    return out


def columns(flat: list[dict[str, Any]]) -> dict[str, list[Any]]:
    """Flat rows (``flatten``) as a dict of columns, in first-seen order; ``None`` where a row lacks a field."""
    names: dict[str, None] = {}
    for r in flat:
        names.update(dict.fromkeys(r))
    return {k: [r.get(k) for r in flat] for k in names}


def matches(value: Any, want: Any) -> bool:
    """``--where FIELD=VALUE``: ``want`` parsed as JSON where it parses (numbers compare as numbers,
    ``null``, ``true``, lists), else compared as text (also against the value's JSON)."""
    if isinstance(want, bool) or isinstance(value, bool):
        return value is want or (isinstance(want, str) and str(value).lower() == want.lower())
    if isinstance(want, int | float) and isinstance(value, int | float):
        return float(value) == float(want)
    if isinstance(want, str):
        return value == want or str(value) == want or json.dumps(value) == want
    return bool(value == want)


def results_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of stored rows: what names the configuration (and the config fields that
    vary among these rows), the seed and the main metrics."""
    if not rows:
        return "no rows"
    an = Analysis(rows)
    extra = [k for k in an.varying if k not in ("env", "algo", "preset", "noise", "hide") and not k.startswith("params.")]
    head = ["config_id", "env", "setting", "algo", *extra, "seed", "return", "normalised", "mismatch", "held-out",
            "queries"]
    body = []
    for r in sorted(rows, key=lambda r: (config_id(r), int(r["seed"]))):
        cfg = flat_config(r)
        body.append([config_id(r), str(r["env"]), setting(r), algo_label(r), *(show(cfg.get(k, ABSENT)) for k in extra),
                     str(r["seed"]), fmt(r.get("return_mean")), fmt(r.get("normalized_score"), 3),
                     fmt(r.get("mismatch"), 4), fmt(r.get("heldout_error"), 4), fmt(r.get("expert_queries"), 0)])
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in [head, *body])


# -- CSV ---------------------------------------------------------------------------------------------


def csv_fields(rows: list[dict[str, Any]]) -> list[str]:
    """``CSV_FIELDS``, then a column per config field that varies across the rows' configurations
    (``params.KEY`` per varying param) and ``config_id``."""
    an = Analysis(rows)
    return CSV_FIELDS + [k for k in an.varying if k not in CSV_FIELDS] + ["config_id"]


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    fields = csv_fields(rows)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        cfg = flat_config(r)
        d = {k: (r.get(k) if k in CSV_FIELDS else cfg.get(k)) for k in fields}
        d["config_id"] = config_id(r)
        w.writerow({k: json.dumps(v) if isinstance(v, list | dict) else v for k, v in d.items()})
    atomic_write_text(path, buf.getvalue())
