"""The report's plots (matplotlib, PNG) and the learning curves they draw.

``plot(rows, out_dir)`` writes, from the rows grouped into configurations: ``returns.png`` (per
setting, each configuration's mean as a point with its 95% CI: a return has no natural zero and
can be negative, so no bar from 0) and ``mismatch.png`` (the same as bars from 0, a fraction),
``mismatch_vs_demos.png`` (with several numbers of demonstrations), ``curves_*.png`` (per setting
with an iterative configuration: roll-out return — and mismatch where recorded — per iterate or
round, mean ± 95% CI over seeds; integer ticks), ``history_*.png`` (per setting whose rows carry a
training history, ``train_history``: each logged metric against its step, mean ± 95% CI over
seeds, whatever the algorithm's keys) and ``profile.png`` (two tasks or more: the
performance profile of each method with a stratified bootstrap band, and ``above_one_note`` where
a normalised score exceeds 1).
"""

from __future__ import annotations

import re
import textwrap
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from alice_il.experiments.groups import Analysis, Group, algo_order, is_anchor, role, setting, show
from alice_il.experiments.logs import NOT_METRICS, STEP_KEYS
from alice_il.stats import finite, interval, nanmean, performance_profile
from alice_il.utils import atomic_path

#: Why a normalised score can exceed 1.
ABOVE_ONE = ("the expert and random reference returns come from a separate evaluation sample, so a learner's own "
             "evaluation episodes can return more than the expert's")


def above_one_note(scores: Any) -> str:
    """A note on the normalised ``scores`` above 1 (how many, the largest, why: ``ABOVE_ONE``); "" if none is."""
    a = finite(scores)
    n = int((a > 1).sum())
    return f"{n} of {len(a)} normalised scores exceed 1 (largest {a.max():.3f}): {ABOVE_ONE}." if n else ""


# -- learning curves ---------------------------------------------------------------------------------


def curve_keys(row: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The row's per-iterate lists: roll-out returns (``iterate_returns``, ``round_returns``,
    ``dart_round_returns``, …: any list field ending in ``_returns``) and mismatch (``…_mismatch``)."""
    def is_curve(v: Any) -> bool:
        return isinstance(v, list) and len(v) > 0 and all(isinstance(x, int | float) or x is None for x in v)

    ret = sorted(k for k, v in row.items() if k.endswith("_returns") and is_curve(v))
    mm = sorted(k for k, v in row.items() if (k.endswith("_mismatch") or k.endswith("_mismatches")) and is_curve(v))
    return ret, mm


def _x_of(key: str, n: int) -> tuple[np.ndarray, str]:
    if key.startswith("iterate_"):
        return np.arange(n), "iterate (0 = the BC start)"
    return np.arange(1, n + 1), "round"


def curve(g: Group, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95% CI over seeds at each index of ``key``'s lists (ragged lists: the seeds that have it)."""
    lists = [r.get(key) or [] for r in g.rows]
    n = max(len(x) for x in lists)
    mean, lo, hi = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        v = [x[i] for x in lists if i < len(x) and x[i] is not None]
        c = interval(v)
        mean[i] = nanmean(np.array(v, dtype=np.float64)) if v else np.nan
        lo[i], hi[i] = (c.lo, c.hi) if c.method != "—" else (mean[i], mean[i])
    return _x_of(key, n)[0], mean, lo, hi


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9.=-]+", "_", s).strip("_")[:120]


def _scope_name(an: Analysis, scope: list[Group]) -> str:
    g0 = scope[0]
    return _slug("_".join([str(g0.first["env"]), setting(g0.first), f"{g0.first['demos']}demos",
                           *(f"{k}={show(g0.config[k])}" for k in an.extra)]))


def curve_panels(an: Analysis) -> list[tuple[str, list[Group]]]:
    """(file name, groups) per setting with at least one iterative configuration."""
    return [(f"curves_{_scope_name(an, scope)}.png", scope) for scope in an.scopes()
            if any(curve_keys(g.first)[0] or curve_keys(g.first)[1] for g in scope)]


# -- training histories ------------------------------------------------------------------------------

#: The most metrics of one setting's training histories that ``history_*.png`` draws (one panel each).
MAX_HISTORY_PANELS = 8


def history_keys(row: dict[str, Any]) -> tuple[str, list[str]]:
    """The step key and the metric keys of the training history a row carries (``train_history``:
    a plug-in's ``TrainResult.history``, ``logs.member_history``); ("", []) for a row without one."""
    hist = row.get("train_history")
    if not isinstance(hist, list) or not hist or not all(isinstance(p, dict) for p in hist):
        return "", []
    step = next((k for k in STEP_KEYS if any(k in p for p in hist)), "")
    keys = {k for p in hist for k, v in p.items()
            if k not in NOT_METRICS and isinstance(v, int | float) and not isinstance(v, bool)}
    return step, sorted(keys)


def history_curve(g: Group, step: str, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95% CI over seeds of metric ``key`` at each value of ``step`` in the rows' histories
    (the seeds that have it there)."""
    at: dict[float, list[float]] = defaultdict(list)
    for r in g.rows:
        for p in r.get("train_history") or []:
            if isinstance(p, dict) and isinstance(p.get(step), int | float) and isinstance(p.get(key), int | float):
                at[float(p[step])].append(float(p[key]))
    x = np.array(sorted(at))
    mean, lo, hi = (np.full(len(x), np.nan) for _ in range(3))
    for i, v in enumerate(x):
        c = interval(at[v])
        mean[i] = nanmean(np.array(at[v]))
        lo[i], hi[i] = (c.lo, c.hi) if c.method != "—" else (mean[i], mean[i])
    return x, mean, lo, hi


def history_panels(an: Analysis) -> list[tuple[str, list[Group]]]:
    """(file name, the configurations with a training history) per setting that has one."""
    out = []
    for scope in an.scopes():
        mine = [g for g in scope if history_keys(g.first)[1]]
        if mine:
            out.append((f"history_{_scope_name(an, scope)}.png", mine))
    return out


# -- the plots ---------------------------------------------------------------------------------------


def figures(rows: list[dict[str, Any]]) -> Iterator[tuple[str, Any]]:
    """(file name, matplotlib figure) of each plot of ``rows`` (what ``plot`` writes); the caller
    closes each figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    an = Analysis(rows)
    panels: dict[tuple[str, ...], list[Group]] = defaultdict(list)
    for g in an.groups:
        panels[(str(g.first["env"]), setting(g.first), *(f"{k}={show(g.config[k])}" for k in an.extra))].append(g)
    yield "returns.png", _bars(plt, panels, "return_mean", "return", points=True)
    yield "mismatch.png", _bars(plt, panels, "mismatch", "on-policy mismatch")
    if len({int(g.first["demos"]) for g in an.groups}) > 1:
        yield "mismatch_vs_demos.png", _mismatch_vs_demos(plt, panels)
    for name, scope in curve_panels(an):
        yield name, _plot_curves(plt, scope)
    for name, gs in history_panels(an):
        yield name, _plot_history(plt, gs)
    fig = _profile(plt, an)
    if fig is not None:
        yield "profile.png", fig


def plot(rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """Writes the ``figures`` of ``rows`` into ``out_dir`` as PNG: return (points) and mismatch (bars)
    per setting with 95% CIs; mismatch vs #demos; learning curves of iterative algorithms per
    setting; a performance profile over tasks."""
    import matplotlib.pyplot as plt

    paths = []
    for name, fig in figures(rows):
        fig.tight_layout()
        p = out_dir / name
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)
        paths.append(p)
    return paths


def profile_png(rows: list[dict[str, Any]]) -> bytes | None:
    """The performance profile of ``rows`` (``figures``'s ``profile.png``) as PNG bytes; None with
    fewer than two tasks (the leaderboard's figure)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = _profile(plt, Analysis(rows))
    if fig is None:
        return None
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _title(k: tuple[str, ...]) -> str:
    return "\n".join([k[0], ", ".join(k[1:])])


def _bars(plt: Any, panels: dict[tuple[str, ...], list[Group]], metric: str, ylabel: str, points: bool = False) -> Any:
    """One panel per setting: each configuration's mean of ``metric`` with 95% CI error bars, as bars
    from 0, or (``points``) as points."""
    keys = sorted(panels)
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6), squeeze=False)
    for ax, k in zip(axes[0], keys):
        gs = panels[k]
        several = len({int(g.first["demos"]) for g in gs}) > 1
        labels, means, errs = [], [], []
        for g in gs:
            v = g.vals(metric)
            if not np.isfinite(v).any():
                continue
            c, m = interval(v), nanmean(v)
            lo, hi = (c.lo, c.hi) if c.method != "—" else (m, m)
            labels.append(g.label if not several else f"{g.label}\n{g.first['demos']} demos")
            means.append(m)
            errs.append([m - lo, hi - m])
        if not labels:
            continue
        x = np.arange(len(labels))
        if points:
            ax.errorbar(x, means, yerr=np.array(errs).T, fmt="o", capsize=3, color="tab:blue")
            ax.set_xlim(-0.5, len(labels) - 0.5)
        else:
            ax.bar(x, means, yerr=np.array(errs).T, capsize=3, color="tab:blue", alpha=0.8)
        ax.set_xticks(x, labels, rotation=45, ha="right", fontsize=7)
        ax.set_title(_title(k), fontsize=9)
        ax.set_ylabel(ylabel + " (95% CI)")
    return fig


def _mismatch_vs_demos(plt: Any, panels: dict[tuple[str, ...], list[Group]]) -> Any:
    """One panel per setting: each algorithm's mean mismatch against the number of demonstrations."""
    keys = sorted(panels)
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6), squeeze=False)
    for ax, k in zip(axes[0], keys):
        by_algo: dict[str, list[tuple[int, float]]] = defaultdict(list)
        for g in panels[k]:
            by_algo[g.label].append((int(g.first["demos"]), nanmean(g.vals("mismatch"))))
        for a in sorted(by_algo, key=algo_order):
            pts = sorted(by_algo[a])
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=a)
        ticks = sorted({int(g.first["demos"]) for g in panels[k]})
        ax.set_xscale("log")
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("demonstrations")
        ax.set_ylabel("on-policy mismatch")
        ax.set_title(_title(k), fontsize=9)
        ax.legend(fontsize=7)
    return fig


def _profile(plt: Any, an: Analysis) -> Any | None:
    """With two tasks or more: each method's performance profile with its stratified bootstrap band (the anchors left out)."""
    by_task, method_of = an.tasks()
    if len(by_task) < 2:
        return None
    per_algo: dict[str, list[np.ndarray]] = defaultdict(list)
    for gs in by_task.values():
        for g in gs:
            if not is_anchor(g.algo):
                per_algo[method_of[id(g)]].append(g.vals("normalized_score"))
    per_algo = {a: t for a, t in per_algo.items() if sum(len(finite(x)) for x in t)}
    if not per_algo:
        return None
    allv = np.concatenate([finite(x) for t in per_algo.values() for x in t])
    taus = np.linspace(min(0.0, float(np.quantile(allv, 0.01))), max(1.0, float(allv.max())) + 0.01, 201)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for a in sorted(per_algo, key=algo_order):
        prof, band_lo, band_hi = performance_profile(per_algo[a], taus)
        (ln,) = ax.plot(taus, prof, label=f"{a} ({len(per_algo[a])} tasks)")
        ax.fill_between(taus, band_lo, band_hi, color=ln.get_color(), alpha=0.15)
    ax.set_xlabel("normalised score τ (random = 0, expert = 1)")
    ax.set_ylabel("fraction of runs with score > τ")
    ax.set_title(f"Performance profile over {len(by_task)} tasks × seeds (95% stratified bootstrap band)", fontsize=8)
    ax.legend(fontsize=7)
    note = above_one_note(allv)
    if note:
        ax.axvline(1.0, ls=":", lw=1, color="gray")
        ax.text(0.02, 0.03, textwrap.fill(note, 60), transform=ax.transAxes, fontsize=6, va="bottom",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
    return fig


def _plot_curves(plt: Any, scope: list[Group]) -> Any:
    """One setting's learning curves: return (and mismatch) per iterate or round, mean ± 95% CI over
    seeds, on integer ticks."""
    from matplotlib.ticker import MaxNLocator

    ret_keys = {k for g in scope for k in curve_keys(g.first)[0]}
    mm_keys = {k for g in scope for k in curve_keys(g.first)[1]}
    ncols = 2 if mm_keys else 1
    fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 3.8), squeeze=False)
    xlabels = set()
    for col, keys, ylabel in ((0, ret_keys, "roll-out return"), (1, mm_keys, "roll-out mismatch")):
        if col >= ncols:
            continue
        ax = axes[0][col]
        for g in scope:
            for k in sorted(set(curve_keys(g.first)[col]) & keys):
                x, m, lo, hi = curve(g, k)
                xlabels.add(_x_of(k, 1)[1])
                lab = g.label + (f" ({k})" if len(keys) > 1 else "") + f", n={g.n}"
                (ln,) = ax.plot(x, m, marker="o", ms=3, label=lab)
                ax.fill_between(x, lo, hi, color=ln.get_color(), alpha=0.15)
        if col == 0:
            for g in scope:
                if role(g.algo) in ("baseline", "ceiling"):  # BC and the expert
                    ax.axhline(nanmean(g.vals("return_mean")), ls="--", lw=1,
                               color="gray" if role(g.algo) == "baseline" else "black", label=f"{g.label} (evaluation)")
        ax.set_ylabel(ylabel)
        ax.set_xlabel(" / ".join(sorted(xlabels)))
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=6)
    g0 = scope[0].first
    fig.suptitle(f"{g0['env']}, {setting(g0)}, {g0['demos']} demos: mean ± 95% CI over seeds", fontsize=9)
    return fig


def _plot_history(plt: Any, gs: list[Group]) -> Any:
    """One setting's training histories: a panel per metric (``history_keys``), a line per
    configuration, mean ± 95% CI over seeds against its step key."""
    keys = sorted({k for g in gs for k in history_keys(g.first)[1]})[:MAX_HISTORY_PANELS]
    ncols = min(len(keys), 4)
    nrows = -(-len(keys) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.4 * nrows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        steps = set()
        for g in gs:
            step, mine = history_keys(g.first)
            if key not in mine:
                continue
            x, m, lo, hi = history_curve(g, step, key)
            steps.add(step or "index")
            (ln,) = ax.plot(x, m, marker="o", ms=3, label=f"{g.label}, n={g.n}")
            ax.fill_between(x, lo, hi, color=ln.get_color(), alpha=0.15)
        ax.set_title(key, fontsize=9)
        ax.set_xlabel(" / ".join(sorted(steps)))
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(keys):]:
        ax.set_visible(False)
    g0 = gs[0].first
    fig.suptitle(f"{g0['env']}, {setting(g0)}, {g0['demos']} demos\ntraining history: mean ± 95% CI over seeds",
                 fontsize=9)
    return fig
