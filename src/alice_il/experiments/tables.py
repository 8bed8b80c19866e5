"""The report's Markdown sections, each built from the rows grouped into configurations (``Analysis``).

In the order the report (``report.markdown``) puts them: what was run (``what_was_run``), the
results per configuration (``results``), the regimes at a glance (``pivot``), paired comparisons
against the baseline (``comparisons``), gap closed between the baseline and the reference
(``gaps``), aggregates over tasks (``aggregates``) and the plots written beside the report
(``plots_section``). Each caption names the interval methods its table used
(``alice_il.stats.METHOD_TEXT``); ⚠ marks fewer than ``MIN_SEEDS`` seeds.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable
from typing import Any

import numpy as np

from alice_il.experiments.groups import (
    Analysis,
    Group,
    algo_order,
    is_anchor,
    setting,
    show,
)
from alice_il.experiments.plots import above_one_note, curve_panels, history_panels
from alice_il.stats import (
    CI,
    METHOD_TEXT,
    MIN_SEEDS,
    aggregate_ci,
    ci_text,
    finite,
    fmt,
    gap_closed,
    interval,
    iqm_ci,
    nanmean,
    paired,
    probability_of_improvement_ci,
    std,
)

#: Section headings of a report (``report.markdown``) that ``report.summary`` looks for.
WHAT_WAS_RUN, ABOUT, RESULTS, GLANCE = ("## What was run", "## About this suite", "## Results per configuration",
                                        "## Regimes at a glance")


def _method_cell(c: CI, n: int) -> str:
    return c.method + (" ⚠" if n < MIN_SEEDS else "")


def caption(text: str, methods: Iterable[str]) -> list[str]:
    """A table's caption: ``text``, then the interval methods used (``methods``) and the ⚠ note."""
    ms = sorted(set(methods) - {"—"})
    how = "; ".join(METHOD_TEXT[m] for m in ms) or "none (one seed)"
    return [f"*{text} 95% CI: {how}. ⚠: fewer than {MIN_SEEDS} seeds.*", ""]


# -- results per configuration and at a glance -------------------------------------------------------


def results(an: Analysis) -> list[str]:
    """The table of every configuration: seeds, return and mismatch (mean ± std, 95% CI), normalised
    score, the action distance for continuous actions, held-out error and expert queries."""
    out = ["", RESULTS, ""]
    continuous = _has_action_distance(an.groups)
    lines, methods = [], []
    for g in an.groups:
        ret, mm, he, ns, q = (g.vals(k) for k in ("return_mean", "mismatch", "heldout_error", "normalized_score",
                                                   "expert_queries"))
        c, cm = interval(ret), interval(mm)
        methods += [c.method, cm.method]
        dist = [_dist_cell(g.vals("action_distance"))] if continuous else []
        lines.append("| " + " | ".join([
            *an.labels(g), str(g.n), _method_cell(c, g.n),
            f"{fmt(nanmean(ret))} ± {fmt(std(ret))}", ci_text(c, 1), fmt(nanmean(ns), 3),
            f"{fmt(nanmean(mm), 4)} ± {fmt(std(mm), 4)}", ci_text(cm, 4), *dist, fmt(nanmean(he), 4),
            fmt(nanmean(q), 0)]) + " |")
    out += caption("Return and mismatch: mean ± std (ddof = 1) over seeds, and the 95% CI of the mean (CI column: "
                   "the method used)." + (_DIST_TEXT if continuous else ""), methods)
    out += an.header("seeds", "CI", "return", "95% CI", "normalised", "mismatch", "95% CI",
                     *(["action distance"] if continuous else []), "held-out err", "expert queries")
    return out + lines


_DIST_TEXT = (" Continuous actions also get the graded companion of the thresholded mismatch, the action distance: "
              "the mean over visited states of |a − a*| / (high − low), averaged over action dimensions (0 = the "
              "expert's action; mean ± std over seeds).")


def _has_action_distance(groups: list[Group]) -> bool:
    return any(np.isfinite(g.vals("action_distance")).any() for g in groups)


def _dist_cell(d: np.ndarray) -> str:
    return "—" if not np.isfinite(d).any() else f"{fmt(nanmean(d), 4)} ± {fmt(std(d), 4)}"


def pivot(an: Analysis) -> list[str]:
    """Settings × algorithms at the most common number of demonstrations: normalised score and
    mismatch, mean [95% CI]; the regime comes from the preset. Empty for a single setting."""
    from alice_il.experiments.presets import PRESETS

    counts: dict[int, int] = defaultdict(int)
    for g in an.groups:
        counts[int(g.first["demos"])] += 1
    demos = max(counts, key=lambda d: counts[d])
    gs = [g for g in an.groups if int(g.first["demos"]) == demos]
    row_of = {id(g): (str(g.first["env"]), setting(g.first), *(show(g.config[k]) for k in an.extra)) for g in gs}
    settings = sorted(set(row_of.values()))
    algos = sorted({g.label for g in gs}, key=algo_order)
    if len(settings) < 2 or len(algos) < 2:
        return []
    cell = {(row_of[id(g)], g.label): g for g in gs}
    lines, methods = [], []
    continuous = _has_action_distance(gs)
    for s in settings:
        preset = PRESETS.get(s[1], {})
        regime = preset.get("regime", "—") + (f"<br>diagnose: {preset['diagnose']}" if "diagnose" in preset else "")
        cells = []
        for a in algos:
            gc = cell.get((s, a))
            if gc is None:
                cells.append("—")
                continue
            ns, mm, ad = gc.vals("normalized_score"), gc.vals("mismatch"), gc.vals("action_distance")
            c, cm = interval(ns), interval(mm)
            methods += [c.method, cm.method]
            dist = ""
            if np.isfinite(ad).any():
                cd = interval(ad)
                methods.append(cd.method)
                dist = f"<br>ad {fmt(nanmean(ad), 3)} {ci_text(cd, 3)}"
            cells.append(f"{fmt(nanmean(ns), 2)} {ci_text(c, 2)}<br>mm {fmt(nanmean(mm), 3)} {ci_text(cm, 3)}"
                         + dist + (" ⚠" if gc.n < MIN_SEEDS else ""))
        lines.append("| " + " | ".join([*s, regime, *cells]) + " |")
    head = ["env", "setting", *an.extra, "regime", *algos]
    return (["", f"{GLANCE} ({demos} demonstrations)", ""]
            + caption("The regime is the preset's; under it, `alice-il diagnose`'s verdict on the preset (3 BC seeds on "
                      "one demonstration set) where it was run. "
                      "Normalised score (random = 0, expert = 1) and on-policy mismatch (mm), mean [95% CI] over seeds"
                      + ("; for continuous actions also the action distance (ad, mean |a − a*| / (high − low) on visited "
                         "states)." if continuous else "."), methods)
            + ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + lines)


# -- against the baseline and the reference ---------------------------------------------------------


def comparisons(an: Analysis) -> list[str]:
    """Every contender against its setting's baseline, paired on the seeds both have: Δ return and
    Δ mismatch with their 95% CIs, and the fraction of seeds improved."""
    lines, methods = [], []
    for scope in an.scopes():
        base = an.baseline(scope)
        if base is None:
            continue
        for g in scope:
            if g is base or is_anchor(g.algo):
                continue
            c = paired(g.by_seed("return_mean"), base.by_seed("return_mean"))
            m = paired(g.by_seed("mismatch"), base.by_seed("mismatch"))
            if c is None:
                continue
            methods += [c["method"]] + ([m["method"]] if m else [])
            ms = [fmt(m["diff"], 4, True), ci_text(CI(m["lo"], m["hi"], m["method"]), 4, True)] if m else ["—", "—"]
            lines.append("| " + " | ".join([*an.labels(g), str(c["n"]), _method_cell(CI(0, 0, c["method"]), c["n"]),
                                            fmt(c["diff"], 1, True), ci_text(CI(c["lo"], c["hi"], c["method"]), 1, True),
                                            f"{c['wins']:.2f}", *ms]) + " |")
    if not lines:
        return []
    return (["", "## Paired comparison against BC (same seeds, same demonstrations)", ""]
            + caption("Δ = algo − BC of the per-seed means, on the seeds both have; wins vs BC = fraction of those "
                      "seeds on which the algorithm's return beats BC's (ties count ½; not the probability of "
                      "improvement of the aggregates, which compares every run with every run); lower mismatch is "
                      "better.",
                      methods)
            + an.header("n", "CI", "Δ return vs BC", "95% CI", "wins vs BC", "Δ mismatch", "95% CI") + lines)


def _diff_cell(d: dict[str, Any] | None, digits: int) -> str:
    return f"{fmt(d['diff'], digits, True)} {ci_text(CI(d['lo'], d['hi'], d['method']), digits, True)}" if d else "—"


def _clear(d: dict[str, Any] | None, sign: int) -> bool:
    """Whether DAgger − BC is clearly on the side the bounds need (``sign`` +1: above, −1: below)."""
    return d is not None and (d["lo"] > 0 if sign > 0 else d["hi"] < 0)


def _reference_line(an: Analysis, base: Group, ref: Group, why: str, d_ret: dict[str, Any] | None,
                    d_mm: dict[str, Any] | None) -> str:
    """One setting's reference point: reference − baseline (paired) and the reference's recovery."""
    b_ret, r_ret = base.by_seed("return_mean"), ref.by_seed("return_mean")
    common = sorted(set(b_ret) & set(r_ret))
    exp, rec = nanmean(base.vals("expert_return_mean")), math.nan
    if common and math.isfinite(exp):
        bm, dm = (float(np.mean([v[s] for s in common])) for v in (b_ret, r_ret))
        rec = (dm - bm) / (exp - bm) if exp != bm else math.nan
    labels = an.labels(ref)
    return "| " + " | ".join([
        *labels[:3], *labels[4:], f"{ref.label} ({why})", str(len(common)),
        _diff_cell(d_ret, 1) + ("" if _clear(d_ret, +1) else " ‡"), _diff_cell(d_mm, 4) + ("" if _clear(d_mm, -1) else " ‡"),
        fmt(rec, 2)]) + " |"


def gaps(an: Analysis) -> list[str]:
    """Gap closed between each setting's baseline (0) and reference (1), for return and mismatch,
    beside the reference points (reference − baseline and the reference's recovery)."""
    lines: list[str] = []
    refs: list[str] = []
    notes: list[str] = []
    methods: list[str] = []
    ref_methods: list[str] = []
    for scope in an.scopes():
        base = an.baseline(scope)
        ref, why = an.reference(scope)
        if base is None or ref is None:
            if base is not None and why:
                notes.append(f"{' '.join(an.labels(base)[:3])}: {why}; no gap closed.")
            continue
        d_ret = paired(ref.by_seed("return_mean"), base.by_seed("return_mean"))
        d_mm = paired(ref.by_seed("mismatch"), base.by_seed("mismatch"))
        ok_ret, ok_mm = _clear(d_ret, +1), _clear(d_mm, -1)
        ref_methods += [d["method"] for d in (d_ret, d_mm) if d]
        refs.append(_reference_line(an, base, ref, why, d_ret, d_mm))
        b_ret, r_ret = base.by_seed("return_mean"), ref.by_seed("return_mean")
        for g in scope:
            if g is base or g is ref or is_anchor(g.algo):
                continue
            gr = gap_closed(g.by_seed("return_mean"), b_ret, r_ret)
            gm = gap_closed(g.by_seed("mismatch"), base.by_seed("mismatch"), ref.by_seed("mismatch"))
            if gr is None:
                continue
            methods += [gr["method"]] + ([gm["method"]] if gm else [])
            cells = [fmt(gr["value"], 2), ci_text(CI(gr["lo"], gr["hi"], gr["method"]), 2) + ("" if ok_ret else " ‡")]
            cells += ([fmt(gm["value"], 2), ci_text(CI(gm["lo"], gm["hi"], gm["method"]), 2) + ("" if ok_mm else " ‡")]
                      if gm else ["—", "—"])
            lines.append("| " + " | ".join([*an.labels(g), str(gr["n"]), _method_cell(CI(0, 0, gr["method"]), gr["n"]),
                                            *cells]) + " |")
    if not refs and not notes:
        return []
    out = ["", "## Gap closed (the paper's bounds: BC below, DAgger above)", "",
           "*Gap closed = (algo − BC) / (DAgger − BC), the ratio of the means over the seeds all three have, for "
           "return and for on-policy mismatch (0 = BC, 1 = the reference DAgger, > 1 beyond it). The reference DAgger "
           "of a setting is the one marked `reference = true`, else the `dagger` cell with default params. DAgger's "
           "recovery = (DAgger − BC) / (expert − BC) of return is a different quantity. ‡: DAgger − BC's CI does not "
           "exclude 0 on the side the bounds need (DAgger above BC in return, below in mismatch): the ratio's "
           "denominator may be ≈ 0 or of the wrong sign, and a gap closed marked ‡ is not meaningful.*", ""]
    if refs:
        head = ["env", "setting", "demos", *an.extra, "reference DAgger", "n", "DAgger − BC return [95% CI]",
                "DAgger − BC mismatch [95% CI]", "DAgger's recovery"]
        out += caption("Reference points per setting: DAgger − BC, paired on the seeds both have.", ref_methods)
        out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + refs
    if lines:
        out += [""] + caption("Gap closed per configuration.", methods)
        out += an.header("n", "CI", "gap closed (return)", "95% CI", "gap closed (mismatch)", "95% CI") + lines
    if notes:
        out += [""] + [f"* {n}" for n in notes]
    return out


# -- over tasks, and the plots -----------------------------------------------------------------------


def _per_method(an: Analysis) -> tuple[dict[str, list[np.ndarray]], dict[str, tuple[list[np.ndarray], list[np.ndarray]]]]:
    """Per method label (the anchors left out): its normalised scores per task; and, on the tasks with
    a baseline (BC) other than itself, its scores and the baseline's beside them."""
    by_task, labels = an.tasks()
    per: dict[str, list[np.ndarray]] = defaultdict(list)
    vs: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = defaultdict(lambda: ([], []))
    for gs in by_task.values():
        base = an.baseline(gs)
        for g in gs:
            if is_anchor(g.algo):
                continue
            per[labels[id(g)]].append(g.vals("normalized_score"))
            if base is not None and g is not base:
                vs[labels[id(g)]][0].append(g.vals("normalized_score"))
                vs[labels[id(g)]][1].append(base.vals("normalized_score"))
    return per, vs


def _aggregate_line(lab: str, tasks: list[np.ndarray], vs: tuple[list[np.ndarray], list[np.ndarray]] | None,
                    iqm: tuple[float, CI]) -> str:
    m, c = iqm
    few = " ⚠" if min(len(finite(t)) for t in tasks) < MIN_SEEDS else ""
    g, cg = aggregate_ci(tasks, "optimality gap")
    p, cp = probability_of_improvement_ci(*vs) if vs else (math.nan, CI(math.nan, math.nan, "—"))
    runs = int(sum(len(finite(t)) for t in tasks))
    return (f"| {lab} | {len(tasks)} | {runs} | {fmt(m, 3)} | {ci_text(c, 3)}{few} | "
            f"{fmt(nanmean(np.concatenate(tasks)), 3)} | {fmt(g, 3)} | {ci_text(cg, 3)}{few} | {fmt(p, 2)} | "
            f"{ci_text(cp, 2)}{few if vs else ''} |")


def ranked_iqm(per: dict[str, list[np.ndarray]]) -> list[tuple[str, tuple[float, CI]]]:
    """Method labels with their IQM and its CI (``stats.iqm_ci`` of their per-task scores), ranked by
    the IQM, highest first; ties (and NaN, last) in registry order."""
    got = {lab: iqm_ci(per[lab]) for lab in sorted(per, key=algo_order)}
    return sorted(got.items(), key=lambda x: -x[1][0] if math.isfinite(x[1][0]) else math.inf)


def aggregates(an: Analysis) -> list[str]:
    """With two tasks or more, per method over tasks × seeds of the normalised score (the anchors left
    out): the IQM, the mean, the optimality gap and the probability of improvement over BC, as rliable
    defines them, with stratified bootstrap CIs."""
    by_task, _ = an.tasks()
    if len(by_task) < 2:
        return []
    per, vs = _per_method(an)
    per = {lab: t for lab, t in per.items() if sum(len(finite(x)) for x in t)}
    if not per:
        return []
    lines = [_aggregate_line(lab, per[lab], vs.get(lab), m) for lab, m in ranked_iqm(per)]
    out = ["", f"## Aggregates over {len(by_task)} tasks (rliable-style)", "",
           "*IQM = interquartile mean (the mean of the middle 50% of runs, `scipy.stats.trim_mean(x, 0.25)`) of the "
           "normalised score over tasks × seeds, per algorithm (the anchors expert and random left out), the rows ranked "
           "by it (highest first; ties in registry order); mean: of all "
           "its runs; optimality gap: the mean of max(1 − score, 0) over its runs (the shortfall below the expert); "
           "P(improvement vs BC): per task, the probability that one of its runs beats one of BC's (Mann–Whitney U / "
           "(n·m), ties ½), averaged over the tasks BC has — all as in rliable (Agarwal et al., 2021). 95% CI: "
           f"{METHOD_TEXT['strat']}; for P(improvement) the two algorithms' seeds are resampled independently. "
           f"⚠: a task with fewer than {MIN_SEEDS} seeds (the interval is then too narrow). Performance profile: "
           "`profile.png`.*", ""]
    note = above_one_note(np.concatenate([x for t in per.values() for x in t]))
    if note:
        out += [f"*{note}*", ""]
    if len({len(t) for t in per.values()}) > 1:
        out += ["*The algorithms ran on different sets of tasks (tasks column): compare rows with the same tasks only.*", ""]
    head = ["algorithm", "tasks", "runs", "IQM normalised", "95% CI", "mean normalised", "optimality gap", "95% CI",
            "P(improvement vs BC)", "95% CI"]
    return out + ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + lines


def plots_section(an: Analysis) -> list[str]:
    """The plots ``plots.plot`` writes beside the report, and what each shows."""
    out = ["", "## Plots", ""]
    out.append("* `returns.png`, `mismatch.png`: per setting, the mean of each configuration with 95% CI error bars "
               "(the rule above); the return as points (it has no natural zero and can be negative), the mismatch as "
               "bars from 0.")
    if len({int(g.first["demos"]) for g in an.groups}) > 1:
        out.append("* `mismatch_vs_demos.png`: mean on-policy mismatch against the number of demonstrations.")
    by_task, _ = an.tasks()
    if len(by_task) >= 2 and any(not is_anchor(g.algo) for g in an.groups):
        out.append("* `profile.png`: performance profile, the fraction of runs (tasks × seeds) with normalised score > τ "
                   "per algorithm, with a 95% stratified bootstrap band (and a note where a score exceeds 1).")
    curves = [f for f, _ in curve_panels(an)]
    if curves:
        out.append("* Learning curves: roll-out return per iterate or round, on the algorithm's own training roll-outs, "
                   "mean ± 95% CI over seeds (mismatch too where the rows record it; dashed: BC's and the expert's "
                   "evaluation return): " + ", ".join(f"`{f}`" for f in curves) + ".")
    hist = history_panels(an)
    if hist:
        names = sorted({g.label for _, gs in hist for g in gs}, key=algo_order)
        out.append("* Training histories (" + ", ".join(f"`{n}`" for n in names) + "): each metric the algorithm logs in "
                   "its history rows (its row's `train_history`) against its step, mean ± 95% CI over seeds: "
                   + ", ".join(f"`{f}`" for f, _ in hist) + ".")
    return out
