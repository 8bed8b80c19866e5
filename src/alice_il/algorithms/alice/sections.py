"""ALICE's own report section (``Spec.report_sections`` of ``alice``): its candidates.

``alice`` fits two candidates on 80% of the demonstrations — the α choice of ALICE-Cov iterative
and the ALICE-Cov forward policy — scores each by how well its roll-outs stay inside the
demonstrations' support, and refits the chosen one on all of them (where the coverage gate left
the seed open). ``candidates`` compares the candidates, the rules that pick between them and the
refit, from the rows' ``forward_score`` / ``iterative_score`` and the candidates' returns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from alice_il.algorithms.sections import Analysis, Group

# alice_il.stats (SciPy) is imported where a cell is drawn, as in algorithms/sections.py.

CANDIDATE_RULES = ("coverage_t", "coverage_h")


def candidate_seed(r: dict[str, Any]) -> dict[str, Any] | None:
    """One ``alice`` row's candidate comparison (None where the gate fired or the row predates the
    scores): the two candidates' 80%-fit evaluation returns, each rule's pick and the roll-out lengths."""
    fw, it = r.get("forward_score"), r.get("iterative_score")
    if not (isinstance(fw, dict) and isinstance(it, dict)):
        return None
    a = r.get("alpha_selected")
    ret = {"forward": r.get("forward_return"), "iterative": r.get(f"alpha_{float(a):g}_return") if a is not None else None}
    picks = {c: ("forward" if fw[c] > it[c] else "iterative") if c in fw and c in it else None for c in CANDIDATE_RULES}
    return {"seed": int(r["seed"]), "chosen": r.get("candidate"), "ret": ret, "picks": picks,
            "steps": (fw.get("steps"), it.get("steps")), "returned": r.get("return_mean"), "bc80": r.get("alpha_0_return")}


def mean_of(vals: list[Any]) -> str:
    """The mean of ``vals`` formatted, or "—" when any is missing."""
    from alice_il.stats import fmt

    return "—" if not vals or any(x is None for x in vals) else fmt(float(np.mean([float(x) for x in vals])))


def candidates(an: Analysis) -> list[str]:
    """``alice``'s candidate choice per configuration: the forward policy against the α choice."""
    lines, refit_lines = [], []
    for scope in an.scopes():
        for g in scope:
            seeds = [c for c in map(candidate_seed, g.rows) if c is not None]
            if not seeds:
                continue
            gated = sum(bool(r.get("coverage_gate")) for r in g.rows)
            cells = [str(len(seeds)), str(gated), f"{sum(c['chosen'] == 'forward' for c in seeds)}/{len(seeds)}",
                     mean_of([c["ret"]["iterative"] for c in seeds]), mean_of([c["ret"]["forward"] for c in seeds])]
            for rule in CANDIDATE_RULES:
                picks = [c["picks"][rule] for c in seeds]
                cells += (["—", "—"] if None in picks else
                          [f"{picks.count('forward')}/{len(seeds)}", mean_of([c["ret"][k] for c, k in zip(seeds, picks)])])
            both = [c["ret"] for c in seeds]
            best = [max(b["forward"], b["iterative"]) if None not in b.values() else None for b in both]
            cells += [mean_of(best), mean_of([c["steps"][1] for c in seeds]), mean_of([c["steps"][0] for c in seeds])]
            lines.append("| " + " | ".join([*an.labels(g), *cells]) + " |")
            refit_lines.append(refit_line(an, g, seeds, an.baseline(scope)))
    if not lines:
        return []
    return (["", "## ALICE's candidates: the forward policy against the α choice", "",
             "*For `alice` rows whose coverage gate left the seed open: the two candidates as fitted on 80% of the "
             "demonstrations, the α choice (iterative) and ALICE-Cov forward, each evaluated (`alpha_<α>_return`, "
             "`forward_return`; the returned policy is the chosen one refitted on all demonstrations). Per rule, how "
             "often it picks the forward policy and the mean evaluation return of its picks: `coverage_t` (the "
             "default: the candidate whose roll-out (state, t / T) rows are more often inside the demonstrations' "
             "support) and `coverage_h` (the same covered rows counted over the steps every demonstration reached, so "
             "falling early is not rewarded). The better of the two per seed is the ceiling of any rule; steps = mean "
             "length of each candidate's scoring roll-outs.*", ""]
            + an.header("open seeds", "gated", "forward chosen", "α choice (80%)", "forward (80%)",
                        "coverage_t: forward", "coverage_t: return", "coverage_h: forward", "coverage_h: return",
                        "better of the two", "steps (α choice)", "steps (forward)") + lines
            + ["", "*The refit, on the same open seeds: whether the chosen candidate was the one with the higher "
               "80%-fit return; the chosen candidate's 80%-fit return and the returned policy's (the chosen one fitted "
               "again on all demonstrations, evaluated on the same episodes); their paired difference, overall and by "
               "the candidate chosen; and the α = 0 candidate's 80%-fit return (a BC on 80% of the trajectories with "
               "its best-on-validation weights) against the setting's BC, on the seeds both have (n). Two fits of one "
               "policy class differ by more than their data where a task is sensitive to the fit: read these as that "
               "spread, not only as the refit's effect. Mean [95% CI, as in the paired comparison] (k/n above 0).*", ""]
            + an.header("open seeds", "chosen = better at 80%", "chosen (80%)", "returned (evaluation)",
                        "returned − chosen (80%)", "iterative chosen", "forward chosen", "α = 0 (80%) − BC")
            + refit_lines)


def paired_cell(d: list[float]) -> str:
    """Mean [95% CI] (k/n above 0) of paired differences; "—" without any."""
    from alice_il.stats import ci_text, fmt, interval

    if not d:
        return "—"
    a = np.array(d, dtype=np.float64)
    return f"{fmt(float(a.mean()), 1, True)} {ci_text(interval(a), 1, True)} ({int((a > 0).sum())}/{len(a)})"


def refit_line(an: Analysis, g: Group, seeds: list[dict[str, Any]], base: Group | None) -> str:
    """One configuration's refit row of the candidates section (see ``candidates``)."""
    full = [c for c in seeds if c["returned"] is not None and None not in c["ret"].values() and c["chosen"] in c["ret"]]
    chosen = [float(c["ret"][c["chosen"]]) for c in full]
    other = [float(c["ret"]["forward" if c["chosen"] == "iterative" else "iterative"]) for c in full]
    diff = {k: [float(c["returned"]) - float(c["ret"][c["chosen"]]) for c in full if k in ("all", c["chosen"])]
            for k in ("all", "iterative", "forward")}
    bc = base.by_seed("return_mean") if base else {}
    bc80 = [float(c["bc80"]) - bc[c["seed"]] for c in seeds if c["bc80"] is not None and c["seed"] in bc]
    return "| " + " | ".join([
        *an.labels(g), str(len(seeds)), f"{sum(a > b for a, b in zip(chosen, other))}/{len(full)}",
        mean_of(chosen), mean_of([c["returned"] for c in full]), paired_cell(diff["all"]),
        paired_cell(diff["iterative"]), paired_cell(diff["forward"]), paired_cell(bc80)]) + " |"
