"""Statistics of per-seed values, and how a number and an interval read in a table cell.

Arrays (or dicts seed → value) in, numbers out: no rows, no Markdown. The report
(``alice_il.experiments.report``) and the algorithms' own report sections use them.

* **Intervals** (``interval``): the 95% CI of the mean over seeds — a BCa bootstrap
  (``scipy.stats.bootstrap``, seeded) for ≥ ``MIN_SEEDS`` values, a Student t interval below that
  or when BCa fails (e.g. all values equal), none for one value. ``CI.method`` names the method
  (a key of ``METHOD_TEXT``).
* **Paired differences** (``paired``) and **gap closed** (``gap_closed``) on the seeds the
  configurations share.
* **Aggregates over tasks** as rliable defines them (Agarwal et al., "Deep RL at the edge of the
  statistical precipice"): the IQM, mean, median and optimality gap (``AGGREGATES``,
  ``aggregate``, ``aggregate_ci``, ``iqm_ci``), the probability of improvement
  (``probability_of_improvement``, ``_ci``), each with a stratified percentile bootstrap
  (``stratified_resamples``: runs resampled within each task), and performance profiles
  (``performance_profile``). ``tests/test_rliable_match.py`` checks them against rliable.

No results row goes through this module (it is outside the code digest,
``experiments/provenance.py``): a statistic a row records is computed by the code that makes it.
"""

from __future__ import annotations

import functools
import inspect
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

LEVEL = 0.95
#: Fewest seeds for a bootstrap interval (and below which the report warns).
MIN_SEEDS = 5
N_RESAMPLES = 10_000

METHOD_TEXT = {
    "BCa": f"BCa bootstrap of the mean over seeds (scipy.stats.bootstrap, {N_RESAMPLES:,} resamples)",
    "t": "Student t interval of the mean over seeds (n − 1 degrees of freedom)",
    "t-delta": "delta-method Student t interval of the ratio of means (n − 1 degrees of freedom)",
    "BCa-paired": f"paired BCa bootstrap over seeds of the ratio of means (scipy.stats.bootstrap, {N_RESAMPLES:,} resamples)",
    "strat": f"stratified percentile bootstrap ({N_RESAMPLES:,} resamples; seeds resampled within each task)",
    "—": "no interval (one seed)",
}
"""What each interval method is, as a caption says it (keys: ``CI.method``)."""


@dataclass(frozen=True)
class CI:
    lo: float
    hi: float
    method: str
    """``BCa`` | ``t`` | ``BCa-paired`` | ``t-delta`` | ``strat`` | ``—`` (keys of ``METHOD_TEXT``)."""


def finite(x: Any) -> np.ndarray:
    """``x`` as a flat float64 array without its NaN and infinite values."""
    a = np.asarray(x, dtype=np.float64).ravel()
    return a[np.isfinite(a)]


def nanmean(x: Any) -> float:
    """The mean of the finite values; NaN without any."""
    a = finite(x)
    return float(a.mean()) if len(a) else math.nan


def rng_kw(seed: int) -> dict[str, Any]:
    """``scipy.stats.bootstrap``'s generator argument (``rng`` from SciPy 1.15, ``random_state`` before)."""
    name = "rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state"
    return {name: np.random.default_rng(seed)}


def std(x: Any) -> float:
    """Sample std over seeds (ddof = 1); NaN below two values."""
    a = finite(x)
    return float(np.std(a, ddof=1)) if len(a) >= 2 else math.nan


def t_critical(n: int, level: float = LEVEL) -> float:
    """The two-sided Student t quantile of ``n`` values (n − 1 degrees of freedom)."""
    return float(stats.t.ppf((1 + level) / 2, n - 1))


def t_interval(x: Any, level: float = LEVEL) -> CI:
    a = finite(x)
    n = len(a)
    if n < 2:
        return CI(math.nan, math.nan, "—")
    m, se = float(a.mean()), float(np.std(a, ddof=1)) / math.sqrt(n)
    h = t_critical(n, level) * se
    return CI(m - h, m + h, "t")


def interval(x: Any, level: float = LEVEL, seed: int = 0) -> CI:
    """95% CI of the mean over seeds: BCa bootstrap for n ≥ ``MIN_SEEDS`` (the t interval if BCa
    fails, e.g. all values equal), the t interval below that, none for one value. NaN dropped."""
    return _interval(tuple(float(v) for v in finite(x)), level, seed)


@functools.lru_cache(maxsize=65536)
def _interval(values: tuple[float, ...], level: float, seed: int) -> CI:
    a = np.array(values, dtype=np.float64)
    if len(a) >= MIN_SEEDS and np.ptp(a) > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = stats.bootstrap((a,), np.mean, confidence_level=level, n_resamples=N_RESAMPLES, method="BCa",
                                      **rng_kw(seed))
                lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
                if math.isfinite(lo) and math.isfinite(hi):
                    return CI(lo, hi, "BCa")
            except (ValueError, FloatingPointError):
                pass
    return t_interval(a, level)


def bootstrap_ci(x: Any, n_boot: int = N_RESAMPLES, seed: int = 0, level: float = LEVEL) -> tuple[float, float]:
    """(lo, hi) of ``interval`` (``n_boot`` is ignored)."""
    c = interval(x, level, seed)
    return c.lo, c.hi


def paired(a: dict[int, float], b: dict[int, float]) -> dict[str, Any] | None:
    """a − b on the seeds both have: mean difference, its 95% CI (``interval``), and ``wins``, the
    fraction of seeds on which a is higher (ties count ½). None below two common seeds."""
    common = sorted(set(a) & set(b))
    if len(common) < 2:
        return None
    d = np.array([a[s] - b[s] for s in common], dtype=np.float64)
    c = interval(d)
    return {"n": len(common), "diff": float(d.mean()), "lo": c.lo, "hi": c.hi, "method": c.method,
            "wins": float(np.mean(d > 0) + 0.5 * np.mean(d == 0))}


def gap_closed(algo: dict[int, float], bc: dict[int, float], dagger: dict[int, float],
               level: float = LEVEL, seed: int = 0) -> dict[str, Any] | None:
    """(mean algo − mean BC) / (mean DAgger − mean BC) over the seeds all three have, with a 95% CI:
    paired BCa bootstrap over seeds of this ratio of means for n ≥ ``MIN_SEEDS`` (resampling a
    seed resamples its three values together), a delta-method t interval below that or if BCa
    fails. None below two common seeds; ``value`` NaN when DAgger and BC have the same mean."""
    common = sorted(set(algo) & set(bc) & set(dagger))
    n = len(common)
    if n < 2:
        return None
    a, b, d = (np.array([v[s] for s in common], dtype=np.float64) for v in (algo, bc, dagger))
    den = float(d.mean() - b.mean())
    if den == 0:
        return {"n": n, "value": math.nan, "lo": math.nan, "hi": math.nan, "method": "—"}
    value = float(a.mean() - b.mean()) / den

    def ratio(a_: np.ndarray, b_: np.ndarray, d_: np.ndarray, axis: int = -1) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return (a_.mean(axis) - b_.mean(axis)) / (d_.mean(axis) - b_.mean(axis))

    if n >= MIN_SEEDS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = stats.bootstrap((a, b, d), ratio, paired=True, vectorized=True, confidence_level=level,
                                      n_resamples=N_RESAMPLES, method="BCa", **rng_kw(seed))
                lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
                if math.isfinite(lo) and math.isfinite(hi):
                    return {"n": n, "value": value, "lo": lo, "hi": hi, "method": "BCa-paired"}
            except (ValueError, FloatingPointError):
                pass
    # delta method: the ratio's linearisation z_s = ((a_s − b_s) − R (d_s − b_s)) / (mean d − mean b)
    z = ((a - b) - value * (d - b)) / den
    h = t_critical(n, level) * float(np.std(z, ddof=1)) / math.sqrt(n)
    return {"n": n, "value": value, "lo": value - h, "hi": value + h, "method": "t-delta"}


def iqm(x: Any) -> float:
    """Interquartile mean: the mean of the middle 50% of the values (``scipy.stats.trim_mean(x, 0.25)``)."""
    a = finite(x)
    return float(stats.trim_mean(a, 0.25)) if len(a) else math.nan


def _tasks(tasks: Sequence[Any]) -> list[np.ndarray]:
    """The tasks' finite values, tasks without any left out."""
    parts = [finite(t) for t in tasks]
    return [a for a in parts if len(a)]


def stratified_resamples(tasks: Sequence[Any], n_resamples: int = N_RESAMPLES,
                         rng: np.random.Generator | None = None) -> list[np.ndarray]:
    """Per task (its finite values; tasks without any left out), an (R, n_task) array of its runs
    (seeds) resampled with replacement within the task, ``R = n_resamples``."""
    rng = np.random.default_rng(0) if rng is None else rng
    return [a[rng.integers(len(a), size=(n_resamples, len(a)))] for a in _tasks(tasks)]


def stratified_bootstrap(tasks: Sequence[Any], statistic: Callable[[np.ndarray], np.ndarray],
                         n_resamples: int = N_RESAMPLES, seed: int = 0) -> np.ndarray:
    """``statistic`` (of an (R, N) array of pooled runs, along axis 1) on ``n_resamples`` stratified
    resamples: each task's runs (seeds) resampled with replacement within the task, then pooled."""
    return statistic(np.concatenate(stratified_resamples(tasks, n_resamples, np.random.default_rng(seed)), axis=1))


# Aggregates as rliable's ``metrics`` define them, of per-task arrays of runs along the last axis
# (1-D: the point estimate; (R, n_task): R bootstrap resamples at once).


def _iqm_of(parts: list[np.ndarray]) -> Any:
    return stats.trim_mean(np.concatenate(parts, axis=-1), 0.25, axis=-1)


def _mean_of(parts: list[np.ndarray]) -> Any:
    return np.mean([p.mean(-1) for p in parts], axis=0)


def _median_of(parts: list[np.ndarray]) -> Any:
    return np.median([p.mean(-1) for p in parts], axis=0)


def _gap_of(parts: list[np.ndarray]) -> Any:
    return np.maximum(1.0 - np.concatenate(parts, axis=-1), 0.0).mean(-1)


AGGREGATES: dict[str, Callable[[list[np.ndarray]], Any]] = {
    "IQM": _iqm_of, "mean": _mean_of, "median": _median_of, "optimality gap": _gap_of}
"""The aggregates over tasks × runs, as rliable (Agarwal et al., 2021) defines them: ``IQM`` of the
pooled runs (``trim_mean(x, 0.25)``), ``mean`` and ``median`` of the per-task means, ``optimality
gap`` = the mean over the pooled runs of max(1 − x, 0) (γ = 1: the expert of normalised scores)."""


def percentile_ci(boots: np.ndarray, level: float = LEVEL) -> CI:
    """The percentile interval of bootstrap values: their (1 − level)/2 and (1 + level)/2 quantiles."""
    a = (1 - level) / 2
    return CI(float(np.quantile(boots, a)), float(np.quantile(boots, 1 - a)), "strat")


def _aggregate_fn(name: str) -> Callable[[list[np.ndarray]], Any]:
    if name not in AGGREGATES:
        raise ValueError(f"aggregate {name!r} is unknown: use one of {', '.join(AGGREGATES)}")
    return AGGREGATES[name]


def aggregate(tasks: Sequence[Any], name: str = "IQM") -> float:
    """An aggregate over tasks (``AGGREGATES[name]``; per task its runs, e.g. seeds); NaN without a finite value."""
    f, parts = _aggregate_fn(name), _tasks(tasks)
    return float(f(parts)) if parts else math.nan


def aggregate_ci(tasks: Sequence[Any], name: str = "IQM", level: float = LEVEL, seed: int = 0) -> tuple[float, CI]:
    """``aggregate`` and its 95% stratified percentile bootstrap CI (rliable's
    ``get_interval_estimates``: runs resampled within each task). No interval without a finite value."""
    f, parts = _aggregate_fn(name), _tasks(tasks)
    if not parts:
        return math.nan, CI(math.nan, math.nan, "—")
    boots = f(stratified_resamples(parts, N_RESAMPLES, np.random.default_rng(seed)))
    return float(f(parts)), percentile_ci(boots, level)


def iqm_ci(tasks: Sequence[Any], level: float = LEVEL, seed: int = 0) -> tuple[float, CI]:
    """IQM of the runs pooled over tasks and its stratified percentile bootstrap CI."""
    return aggregate_ci(tasks, "IQM", level, seed)


def optimality_gap(x: Any, gamma: float = 1.0) -> float:
    """rliable's optimality gap of runs (normalised scores): the mean of max(γ − x, 0); NaN without a finite value."""
    a = finite(x)
    return float(np.maximum(gamma - a, 0.0).mean()) if len(a) else math.nan


def _p_greater(x: np.ndarray, y: np.ndarray) -> Any:
    """P(X > Y) + ½ P(X = Y) over all pairs (the Mann–Whitney U of x over n·m), along the last axes."""
    gt = (x[..., :, None] > y[..., None, :]).mean((-2, -1))
    return gt + 0.5 * (x[..., :, None] == y[..., None, :]).mean((-2, -1))


def _pairs(x_tasks: Sequence[Any], y_tasks: Sequence[Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    if len(x_tasks) != len(y_tasks):
        raise ValueError(f"x_tasks has {len(x_tasks)} tasks and y_tasks {len(y_tasks)}: "
                         "pass the two algorithms' runs on the same tasks, in the same order")
    pairs = [(finite(x), finite(y)) for x, y in zip(x_tasks, y_tasks)]
    return [(x, y) for x, y in pairs if len(x) and len(y)]


def probability_of_improvement(x_tasks: Sequence[Any], y_tasks: Sequence[Any]) -> float:
    """rliable's average probability of improvement of X over Y: per task P(X > Y), the Mann–Whitney
    U statistic of X's runs against Y's over n·m (ties count ½), averaged over the tasks (those
    where both have a finite value; NaN if none)."""
    pairs = _pairs(x_tasks, y_tasks)
    return float(np.mean([_p_greater(x, y) for x, y in pairs])) if pairs else math.nan


def probability_of_improvement_ci(x_tasks: Sequence[Any], y_tasks: Sequence[Any], level: float = LEVEL,
                                  seed: int = 0) -> tuple[float, CI]:
    """``probability_of_improvement`` and its 95% stratified percentile bootstrap CI, X's and Y's runs
    resampled independently within each task (rliable's ``StratifiedIndependentBootstrap``)."""
    pairs = _pairs(x_tasks, y_tasks)
    if not pairs:
        return math.nan, CI(math.nan, math.nan, "—")
    rng = np.random.default_rng(seed)
    boots = np.zeros(N_RESAMPLES)
    for x, y in pairs:
        xs, ys = (a[rng.integers(len(a), size=(N_RESAMPLES, len(a)))] for a in (x, y))
        boots += _p_greater(xs, ys)
    return probability_of_improvement(x_tasks, y_tasks), percentile_ci(boots / len(pairs), level)


def performance_profile(tasks: Sequence[Any], taus: np.ndarray, seed: int = 0,
                        level: float = LEVEL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fraction of runs (tasks × seeds) with score > τ for each τ, with a stratified bootstrap band."""
    pooled = np.concatenate([finite(t) for t in tasks])
    point = (pooled[:, None] > taus[None, :]).mean(0)
    boots = stratified_bootstrap(tasks, lambda x: (x[:, :, None] > taus[None, None, :]).mean(1),
                                 n_resamples=1000, seed=seed)
    a = (1 - level) / 2
    return point, np.quantile(boots, a, axis=0), np.quantile(boots, 1 - a, axis=0)


# -- text forms --------------------------------------------------------------------------------------


def fmt(x: Any, digits: int = 1, sign: bool = False) -> str:
    """A number with ``digits`` decimals (``sign``: always signed); "—" for a missing or non-finite one."""
    if x is None or not isinstance(x, int | float | np.floating) or not np.isfinite(x):
        return "—"
    if round(float(x), digits) == 0:
        x = 0.0  # no "-0.00"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def ci_text(c: CI, digits: int, sign: bool = False) -> str:
    """An interval as "[lo, hi]" (``fmt``); "—" for none."""
    return f"[{fmt(c.lo, digits, sign)}, {fmt(c.hi, digits, sign)}]" if c.method != "—" else "—"
