"""The report's header, "What was run", from the rows alone: seeds, the budget each algorithm's rows
record (``BUDGET_FIELDS``), what varies and what is constant across configurations, and the interval
methods used (``what_was_run``). The other sections are in ``alice_il.experiments.tables``.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from alice_il.experiments.groups import (
    ABSENT,
    Analysis,
    Group,
    algo_name,
    algo_order,
    is_anchor,
    is_plugin,
    plugins_note,
    seeds_text,
    show,
    sortable,
    value_key,
)
from alice_il.experiments.tables import WHAT_WAS_RUN
from alice_il.stats import METHOD_TEXT, MIN_SEEDS, interval, t_critical


def _range_text(an: Analysis, k: str, text: Callable[[Any], str], groups: list[Group] | None = None) -> str:
    """The values of config field ``k`` across ``groups`` (default: every configuration)."""
    gs = an.groups if groups is None else groups
    vals = sorted({value_key(g.config.get(k, ABSENT)): g.config.get(k, ABSENT) for g in gs}.values(), key=sortable)
    shown = [text(v) for v in vals if v is not ABSENT] + (["unset"] if any(v is ABSENT for v in vals) else [])
    if shown == ["unset"]:
        return "—"
    return shown[0] if len(shown) == 1 else "{" + ", ".join(shown) + "}"


def _int(v: Any) -> str:
    return f"{int(v):,}" if isinstance(v, int | float) and not isinstance(v, bool) else str(v)


_BUDGET = ("steps", "demos", "heldout", "eval_episodes")

#: Row fields that state what an algorithm's training spent (a plug-in's row info, a built-in's own
#: fields), as the header reads them; ``steps`` in a row is the algorithm's own count, not the config's.
BUDGET_FIELDS = {"steps": "optimisation steps", "epochs": "epochs", "timesteps": "timesteps",
                 "env_steps": "environment steps", "sim_steps": "simulator steps", "expert_queries": "expert queries"}


def _counts(vals: list[float]) -> str:
    lo, hi = min(vals), max(vals)
    return _int(lo) if lo == hi else f"{_int(lo)}–{_int(hi)}"


def _training(an: Analysis, gs: list[Group]) -> str:
    """What one algorithm's rows say its training spent: the budget fields they record (per seed),
    and for a built-in the run's optimisation steps per fit (the config's ``steps``) unless they
    record their own."""
    rows = [r for g in gs for r in g.rows]
    parts = []
    for k, what in BUDGET_FIELDS.items():
        vals = [float(r[k]) for r in rows if isinstance(r.get(k), int | float) and not isinstance(r.get(k), bool)
                and math.isfinite(float(r[k]))]
        if vals and (k != "expert_queries" or max(vals) > 0):
            parts.append(f"{_counts(vals)} {what} per seed")
    if not is_plugin(gs[0].algo) and not any("optimisation" in p for p in parts):
        parts.insert(0, f"{_range_text(an, 'steps', _int, gs)} optimisation steps per fit")
    return ", ".join(parts) or ("no budget in its rows (a plug-in states its own in its row info: "
                                + ", ".join(f"`{k}`" for k in BUDGET_FIELDS if k != "expert_queries") + ")")


def _budget(an: Analysis) -> str:
    """The training budget of every algorithm (anchors aside), read from the rows: one phrase if
    they all share it, else per algorithm name."""
    by: dict[str, list[Group]] = defaultdict(list)
    for g in an.groups:
        if not is_anchor(g.algo):
            by[algo_name(g.first)].append(g)
    if not by:
        return f"{_range_text(an, 'steps', _int)} optimisation steps per fit"
    phrases: dict[str, list[str]] = defaultdict(list)
    for name in sorted(by, key=algo_order):
        phrases[_training(an, by[name])].append(name)
    if len(phrases) == 1:
        return next(iter(phrases))
    return "training as each algorithm's rows record it (" + "; ".join(
        f"{', '.join(names)}: {text}" for text, names in phrases.items()) + ")"


def _config_lines(an: Analysis) -> list[str]:
    """The header's fields that vary (with their values) and those held constant; an algorithm by
    its name (a plug-in's registered one)."""
    names = {str(r["algo"]): algo_name(r) for r in an.rows}

    def shown(k: str) -> Callable[[Any], str]:
        return (lambda v: names.get(str(v), show(v))) if k == "algo" else show

    out = []
    if an.varying:
        out.append("* **Varying**: " + "; ".join(f"`{k}` ∈ {_range_text(an, k, shown(k))}" for k in an.varying) + ".")
    const = {k: v for k, v in an.constant.items() if v is not ABSENT and k not in _BUDGET}
    if const:
        out.append("* **Held constant**: " + ", ".join(f"`{k}` = {shown(k)(v)}" for k, v in const.items()) + ".")
    return out


def _row_notes(an: Analysis) -> list[str]:
    """The header's notes on the rows: repeated seeds, datasets, plug-ins, stale rows, and rows of
    plug-ins that ``--report-only`` found without their code."""
    out = []
    dup = sum(g.duplicates for g in an.groups)
    if dup:
        out.append(f"* {dup} more rows repeated a configuration's seed (rows of other code or another expert): the "
                   "later row of each seed is used.")
    out += _dataset_note(an.rows) + plugins_note(an.rows)
    stale = sum(1 for r in an.rows if r.get("stale"))
    if stale:
        out.append(f"* **{stale} of {len(an.rows)} rows are stale** (reused from other code or another expert).")
    unchecked = [r for r in an.rows if r.get("unchecked_plugin")]
    if unchecked:
        names = ", ".join(f"`{n}`" for n in sorted({algo_name(r) for r in unchecked}))
        out.append(f"* **{len(unchecked)} of {len(an.rows)} rows are of plug-ins not importable here** ({names}): read "
                   "by their config, this code and expert; the plug-in's source digest they record (`plugins`) is "
                   "not checked.")
    return out


def what_was_run(an: Analysis, wall_s: float | None = None) -> list[str]:
    """The header, from the rows: seeds, budget, what varies, what is constant, intervals."""
    gs = an.groups
    counts = sorted({g.n for g in gs})
    all_seeds = sorted({s for g in gs for s in g.seeds})
    per = f"{counts[0]} per configuration" if len(counts) == 1 else f"{counts[0]}–{counts[-1]} per configuration"
    out = [WHAT_WAS_RUN, "",
           f"* **{sum(g.n for g in gs)} rows, {len(gs)} configurations**; seeds {seeds_text(all_seeds)} ({per}).",
           f"* **Budget per cell**: {_budget(an)}, "
           f"{_range_text(an, 'demos', _int)} demonstrations (+ {_range_text(an, 'heldout', _int)} held-out "
           f"trajectories), {_range_text(an, 'eval_episodes', _int)} evaluation episodes per seed."]
    out += _config_lines(an) + _row_notes(an)
    methods = sorted({interval(g.vals(k)).method for g in gs for k in ("return_mean", "mismatch")} - {"—"})
    out.append(
        "* **Statistics**: ± is the std over seeds (ddof = 1) of the per-seed mean; intervals are 95% CIs of "
        f"the mean over seeds: {METHOD_TEXT['BCa']} for configurations with ≥ {MIN_SEEDS} seeds (the t interval "
        f"if BCa fails, e.g. all values equal), the {METHOD_TEXT['t']} below that. Used here: "
        + (", ".join(methods) or "none (one seed each)") + ". Mismatch is the on-policy expert mismatch (fraction of learner-visited "
        "states where its action differs from the expert's); held-out error is the same on unseen expert "
        "trajectories; normalised score: random = 0, expert = 1."
    )
    if wall_s is not None:
        out.append(f"* Wall time of this run: {wall_s:.1f} s.")
    few = [g for g in gs if g.n < MIN_SEEDS]
    if few:
        ns = sorted({g.n for g in few})
        tq = ", ".join(f"{t_critical(n):.1f}" for n in ns if n >= 2)
        out += ["", f"> **⚠ Warning: few seeds.** {len(few)} of {len(gs)} configurations have fewer than {MIN_SEEDS} "
                f"seeds ({', '.join(map(str, ns))}). Their intervals are t intervals (normality assumed, "
                f"t₀.₉₇₅ = {tq or '—'}) or absent (one seed); the comparisons below are indicative only. "
                f"Run ≥ {MIN_SEEDS} seeds (`--seeds {MIN_SEEDS}`) for bootstrap intervals."]
    return out


def _dataset_note(rows: list[dict[str, Any]]) -> list[str]:
    """Rows trained on a dataset: what their mismatch and expert return are measured against."""
    made = sorted({f"`{(r.get('config') or {}).get('dataset')}` (made by {r.get('labels_from') or 'an unnamed policy'})"
                   for r in rows if (r.get("config") or {}).get("dataset")})
    if not made:
        return []
    experts = sorted({str(r.get("expert_id")) for r in rows if (r.get("config") or {}).get("dataset")})
    return [f"* **Trained on a dataset**: {', '.join(made)}. Mismatch, the expert's return and the normalised "
            f"score are measured against the expert the run names ({', '.join(experts)}; the shipped expert "
            "unless `--expert`), not necessarily the policy that made the data."]
