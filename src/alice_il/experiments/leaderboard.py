"""A suite's leaderboard: its algorithms ranked by the IQM normalised score over its tasks.

One line per method (an algorithm with its params; the anchors, expert and random, left out),
ranked by the interquartile mean of the normalised score over every task × seed, with the 95%
stratified-bootstrap interval rliable uses (seeds resampled within each task), and, as rliable
defines them, the optimality gap and the probability of improvement over BC. Beside them, per
regime of the presets, the mean gap closed between BC and the reference DAgger (tasks that have
both), the tasks where the method is above / below BC with a paired 95% interval excluding 0
(same seeds and demonstrations), the expert queries its training used per seed, and its mean
wall time per seed.

``zero_query`` answers the benchmark's open question per Goldilocks task: of the methods that
never query the expert (BC and its variants aside), which closes the most of the reference
DAgger's gap over BC, with its paired 95% interval — and says so plainly where none closes a
part of it that its interval can tell from 0.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from alice_il import stats
from alice_il.experiments.groups import (
    Analysis,
    Group,
    algo_name,
    is_anchor,
    is_baseline_variant,
    plugins_note,
    role,
    seeds_text,
    setting,
)
from alice_il.experiments.tables import ranked_iqm

REGIMES = ("easy", "goldilocks", "hard")
MIN_GAP = 0.05
"""A task enters the gap closed only where the reference DAgger's mean normalised score is at least
this much above BC's: below it there is no gap to close (an Easy task), and the ratio of two near-equal
means is noise (a method 0.3 below BC on a task where DAgger is 0.001 above it would "close" −300)."""


def _regime(g: Group) -> str:
    from alice_il.experiments.presets import PRESETS

    return str(PRESETS.get(setting(g.first), {}).get("regime", "—"))


def _has_gap(base: Group, ref: Group) -> bool:
    """Whether the reference DAgger is ``MIN_GAP`` or more above BC in mean normalised score."""
    return bool(np.nanmean(ref.vals("normalized_score")) - np.nanmean(base.vals("normalized_score")) >= MIN_GAP)


def _task_stats(an: Analysis) -> dict[str, dict[str, Any]]:
    """Per method label: its per-task scores (and BC's beside them, on the tasks BC has), gaps closed
    by regime, wins and losses against BC, expert queries and wall times."""
    by_task, labels = an.tasks()
    out: dict[str, dict[str, Any]] = defaultdict(lambda: {"scores": [], "gaps": defaultdict(list), "wins": 0,
                                                          "losses": 0, "paired": 0, "queries": [], "wall": [],
                                                          "mine": [], "bc": []})
    for scope in by_task.values():
        base = an.baseline(scope)
        ref, _ = an.reference(scope)
        for g in scope:
            if is_anchor(g.algo):
                continue
            s = out[labels[id(g)]]
            s["scores"].append(g.vals("normalized_score"))
            s["queries"] += list(g.vals("expert_queries"))
            s["wall"] += list(g.vals("wall_s"))
            if base is not None and g is not base:
                s["mine"].append(g.vals("normalized_score"))
                s["bc"].append(base.vals("normalized_score"))
                d = stats.paired(g.by_seed("return_mean"), base.by_seed("return_mean"))
                if d is not None and d["method"] != "—":
                    s["paired"] += 1
                    s["wins"] += d["lo"] > 0
                    s["losses"] += d["hi"] < 0
            if base is not None and ref is not None and _has_gap(base, ref):
                gc = stats.gap_closed(g.by_seed("return_mean"), base.by_seed("return_mean"), ref.by_seed("return_mean"))
                if gc is not None and np.isfinite(gc["value"]):
                    s["gaps"][_regime(g)].append(gc["value"])
    return out


def ranked(rows: list[dict[str, Any]]) -> list[str]:
    """The ranked table of ``rows`` (one suite's), with its caption; empty without rows."""
    an = Analysis(rows)
    if not an.groups:
        return []
    per = _task_stats(an)
    lines = [(m, label, per[label], c) for label, (m, c) in ranked_iqm({k: s["scores"] for k, s in per.items()})]
    regimes = [r for r in REGIMES if any(s["gaps"].get(r) for _, _, s, _ in lines)]
    head = ["rank", "method", "tasks", "IQM normalised [95% CI]", "optimality gap [95% CI]",
            "P(improvement vs BC) [95% CI]", *(f"gap closed, {r}" for r in regimes),
            "vs BC: above / below / paired", "expert queries per seed", "wall s per seed"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, (m, label, s, c) in enumerate(lines, 1):
        gaps = [f"{stats.fmt(float(np.mean(s['gaps'][r])), 2)} ({len(s['gaps'][r])})" if s["gaps"].get(r) else "—"
                for r in regimes]
        vs = f"{s['wins']} / {s['losses']} / {s['paired']}" if s["paired"] else "—"
        out.append("| " + " | ".join([str(i), f"`{label}`", str(len(s["scores"])),
                                       f"{stats.fmt(m, 3)} {stats.ci_text(c, 3)}", *_agarwal(s), *gaps, vs,
                                       stats.fmt(stats.nanmean(s["queries"]), 0), stats.fmt(stats.nanmean(s["wall"]), 1)])
                   + " |")
    seeds = seeds_text(int(r["seed"]) for r in rows)
    caption = (f"*Ranked by the IQM (the mean of the middle 50% of runs) of the normalised score (random = 0, expert "
               f"= 1) over tasks × seeds (seeds {seeds}), with its 95% stratified-bootstrap interval (seeds resampled "
               "within each task, as rliable does); likewise the optimality gap, the mean shortfall of the runs "
               "below the expert, max(1 − score, 0), and P(improvement vs BC), the probability that a run of the "
               "method beats a run of BC on the same task (Mann–Whitney U / (n·m), ties ½), averaged over the tasks BC "
               "has, with the runs of each resampled independently within each task (Agarwal et al., 2021). Gap closed: (method − BC) / (reference DAgger − BC) of the mean "
               "return per task, averaged over the tasks of the regime where the reference DAgger's mean "
               f"normalised score is at least {MIN_GAP} above BC's (their number in brackets; — where none is: no "
               "gap to close). vs BC: tasks where "
               "the paired 95% interval of the return difference (same seeds and demonstrations) lies above / below 0, "
               "of the tasks paired. Wall s per seed: the mean of its rows' `wall_s`, each seed's share of its "
               "job's wall time in the run that made it, on the machine its rows name (`platform`), where a fit "
               "that another cell of the same run already made is read, not trained. The anchors (expert, "
               "random) are left out.*")
    note = plugins_note(rows)  # the plug-ins' import paths, under the table that names them
    return [caption, "", *out, *(["", *note] if note else [])]


def zero_query(rows: list[dict[str, Any]]) -> list[str]:
    """Per Goldilocks task, the zero-query method that closes the most of the reference DAgger's gap
    over BC (the return's gap closed, paired 95% CI over the common seeds); empty without such tasks."""
    an = Analysis(rows)
    by_task, labels = an.tasks()
    lines = []
    for scope in by_task.values():
        base, (ref, _) = an.baseline(scope), an.reference(scope)
        if base is None or ref is None or _regime(base) != "goldilocks":
            continue
        gaps = []
        for g in scope:
            queries = g.vals("expert_queries")
            if (is_anchor(g.algo) or is_baseline_variant(g.algo) or role(g.algo) == "reference" or not len(queries)
                    or np.nanmax(queries) > 0):
                continue
            gc = stats.gap_closed(g.by_seed("return_mean"), base.by_seed("return_mean"), ref.by_seed("return_mean"))
            if gc is not None and np.isfinite(gc["value"]):
                gaps.append((gc["value"], labels[id(g)], gc))
        if not gaps:
            continue
        best, label, gc = max(gaps, key=lambda x: x[0])
        verdict = (f"`{label}` closes a part its interval tells from 0" if gc["lo"] > 0
                   else "none closes a part its interval tells from 0")
        lines.append("| " + " | ".join([setting(base.first), f"`{label}`", f"{stats.fmt(best, 2)} "
                                        f"[{stats.fmt(gc['lo'], 2)}, {stats.fmt(gc['hi'], 2)}]", str(gc["n"]),
                                        str(len(gaps)), verdict]) + " |")
    if not lines:
        return []
    head = ["Goldilocks task", "best zero-query method", "gap closed [95% CI]", "seeds", "methods compared", "answer"]
    caption = ("*Per Goldilocks task, the method without expert queries (BC and BC+H aside) that closes the most of "
               "the reference DAgger's gap over BC: (method − BC) / (DAgger − BC) of the mean return over the seeds "
               "all three have, with its paired 95% interval (seeds resampled together). 0 = BC, 1 = DAgger.*")
    return [caption, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head), *lines]


def _agarwal(s: dict[str, Any]) -> list[str]:
    """The optimality gap and P(improvement vs BC) cells of a method (``_task_stats``), with their CIs."""
    g, cg = stats.aggregate_ci(s["scores"], "optimality gap")
    cells = [f"{stats.fmt(g, 3)} {stats.ci_text(cg, 3)}"]
    if not s["mine"]:
        return [*cells, "—"]
    p, cp = stats.probability_of_improvement_ci(s["mine"], s["bc"])
    return [*cells, f"{stats.fmt(p, 2)} {stats.ci_text(cp, 2)}"]


def ranking(rows: list[dict[str, Any]], suite: str) -> list[str]:
    """``suite``'s rows (``suites`` labels) as the ranked table alone (the README's)."""
    mine = [r for r in rows if suite in (r["suites"] or [])]
    if not mine:
        return [f"No shipped rows of `{suite}` yet: `alice-il bench {suite}` computes them on your machine."]
    return [f"*`{suite}`: {len(mine)} rows, seeds {_seeds(r['seed'] for r in mine)}, made by {versions(mine)}.*", "",
            *ranked(mine)]


#: Where a page's performance profile of a suite lies, relative to the page (``profile``).
PROFILE = "assets/results/{suite}-profile.png"


def profile(rows: list[dict[str, Any]], suite: str) -> bytes | None:
    """The performance profile of ``suite``'s rows as PNG bytes (None below two tasks): the
    leaderboard's figure, written at ``PROFILE`` beside the page."""
    from alice_il.experiments.plots import profile_png

    mine = [r for r in rows if suite in (r["suites"] or [])]
    return profile_png(mine) if mine else None


def leaderboard(rows: list[dict[str, Any]], suite: str, figure: bool = False) -> list[str]:
    """``suite``'s rows (``suites`` labels): the ranked table (``ranked``), the performance profile
    (with ``figure``: a link to ``PROFILE``, which the caller writes), then its report's "regimes at
    a glance" table (settings × algorithms)."""
    from alice_il.experiments.report import pivot

    mine = [r for r in rows if suite in (r["suites"] or [])]
    if not mine:
        return [f"No shipped rows of `{suite}` yet: `alice-il bench {suite}` computes them on your machine."]
    seeds = _seeds(r["seed"] for r in mine)
    body = [line for line in pivot(Analysis(mine)) if not line.startswith("## ")]
    while body and not body[0]:
        body.pop(0)
    zq = zero_query(mine)
    fig = [f"![The performance profile of `{suite}`: each method's fraction of runs above each normalised score, "
           f"with a 95% stratified-bootstrap band]({PROFILE.format(suite=suite)})", ""] if figure else []
    return [f"*`{suite}`: {len(mine)} rows, seeds {seeds}, made by {versions(mine)}.*", "", *ranked(mine), "", *fig,
            *(["### Zero-query methods in the Goldilocks regime", "", *zq, ""] if zq else []), *body]


def _seeds(seeds: Any) -> str:
    return seeds_text(sorted({int(s) for s in seeds}))


def versions(rows: list[dict[str, Any]]) -> str:
    """The alice-il versions and code digests the rows record (a table says what made it)."""
    versions = ", ".join(sorted({str(r.get("version")) for r in rows}))
    digests = ", ".join(f"{a} `{d}`" for a, d in sorted({(algo_name(r), str(r["code_digest"])) for r in rows}))
    return f"alice-il {versions} (code digests: {digests})"
