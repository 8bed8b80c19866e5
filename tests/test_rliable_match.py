"""The aggregates over tasks (``alice_il.stats``) against rliable's own (Agarwal et al., 2021) on
fixed score matrices of 12 runs × 5 tasks (60 runs per algorithm): point estimates equal to
rounding error; stratified-bootstrap CIs within ``TOL`` of the interval's width of rliable's.

Why a tolerance for the CIs: both are percentile intervals of runs resampled within each task, but
from different generators (rliable: NumPy's global one, 2,000 resamples here; ours: a seeded
``default_rng``, 10,000 resamples), so their ends differ by the bootstrap's Monte Carlo error, about
2% of the width at these counts (measured here: at most 4%, the median's, whose resampled values are
coarse). ``TOL`` = 10% of the width; an unstratified bootstrap misses it by far (62%, checked
below), so the test tells the two resampling schemes apart. rliable is a test-only extra (``pip install -e '.[rliable]'``: it pins ``arch < 8``, which
needs ``pandas < 3``)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from alice_il import stats as st

rly = pytest.importorskip("rliable.library", reason="rliable is a test-only extra: pip install -e '.[rliable]'")
metrics = pytest.importorskip("rliable.metrics")

TOL = 0.10
REPS = 2000
OFFSETS = np.array([-0.4, -0.1, 0.0, 0.3, 0.6])  # tasks far apart: stratifying matters


def scores(seed: int, runs: int = 12, loc: float = 0.6) -> np.ndarray:
    """A (runs × 5 tasks) matrix of normalised scores; task 2 rounded to 0.1, so it has ties."""
    x = np.random.default_rng(seed).normal(loc, 0.2, size=(runs, 5)) + OFFSETS
    x[:, 2] = np.round(x[:, 2], 1)
    return x


def tasks(m: np.ndarray) -> list[np.ndarray]:
    """A matrix's columns: our functions take one array of runs per task."""
    return [m[:, j] for j in range(m.shape[1])]


RLIABLE: dict[str, Callable[[np.ndarray], float]] = {
    "IQM": metrics.aggregate_iqm, "mean": metrics.aggregate_mean, "median": metrics.aggregate_median,
    "optimality gap": metrics.aggregate_optimality_gap}


def rliable_ci(scores_: np.ndarray | list[np.ndarray], func: Callable[..., float]) -> tuple[float, float]:
    np.random.seed(0)  # rliable's StratifiedBootstrap draws from the global generator
    _, ci = rly.get_interval_estimates({"x": scores_}, lambda *a: np.array([func(*a)]), reps=REPS)
    return float(ci["x"][0, 0]), float(ci["x"][1, 0])


def close(ours: st.CI, theirs: tuple[float, float]) -> bool:
    width = theirs[1] - theirs[0]
    return abs(ours.lo - theirs[0]) <= TOL * width and abs(ours.hi - theirs[1]) <= TOL * width


@pytest.mark.parametrize("name", list(RLIABLE))
def test_each_aggregate_equals_rliables_on_the_matrix_and_on_resamples_of_it(name: str) -> None:
    x = scores(0)
    rng = np.random.default_rng(1)
    for m in [x] + [x[rng.integers(12, size=(12, 5)), np.arange(5)] for _ in range(20)]:
        assert st.aggregate(tasks(m), name) == pytest.approx(float(RLIABLE[name](m)), abs=1e-12)
    assert round(st.aggregate_ci(tasks(x), name)[0], 3) == round(float(RLIABLE[name](x)), 3)


def test_the_optimality_gap_counts_only_the_shortfall_below_the_expert() -> None:
    x = np.array([[0.5, 1.2], [1.0, 0.0]])  # 1.2 is clipped to 1: gaps 0.5, 0, 0, 1
    assert st.optimality_gap(x) == pytest.approx(0.375) == pytest.approx(float(metrics.aggregate_optimality_gap(x)))
    assert st.aggregate_ci(tasks(x), "optimality gap")[0] == pytest.approx(0.375)


def test_probability_of_improvement_equals_rliables() -> None:
    x, y = scores(0), scores(1, runs=8, loc=0.5)  # 12 runs against 8, as rliable allows
    y[:, 4] = x[:8, 4]  # a task where the two share their values
    for a, b in ((x, y), (y, x), (x, x)):
        assert st.probability_of_improvement(tasks(a), tasks(b)) == pytest.approx(
            float(metrics.probability_of_improvement(a, b)), abs=1e-12)
    assert st.probability_of_improvement(tasks(x), tasks(x)) == 0.5  # ties count ½
    assert st.probability_of_improvement([[2.0, 3.0]], [[1.0, 2.0]]) == pytest.approx(0.875)  # 3 pairs above, 1 tie
    with pytest.raises(ValueError, match="x_tasks has 5 tasks and y_tasks 4"):
        st.probability_of_improvement(tasks(x), tasks(y)[:4])


@pytest.mark.parametrize("name", list(RLIABLE))
def test_each_aggregates_interval_matches_rliables_stratified_bootstrap(name: str) -> None:
    x = scores(0)
    _, ours = st.aggregate_ci(tasks(x), name)
    assert ours.method == "strat" and close(ours, rliable_ci(x, RLIABLE[name])), (ours, rliable_ci(x, RLIABLE[name]))


def test_an_unstratified_bootstrap_falls_outside_the_tolerance() -> None:
    """The tolerance tells stratified from pooled resampling (runs drawn from all tasks at once)."""
    x = scores(0)
    pooled = x.ravel()[np.random.default_rng(0).integers(x.size, size=(st.N_RESAMPLES, x.size))]
    boots = pooled.mean(1)
    assert not close(st.percentile_ci(boots), rliable_ci(x, metrics.aggregate_mean))


def test_probability_of_improvement_interval_matches_rliables_independent_stratified_bootstrap() -> None:
    """X's and Y's runs resampled independently within each task (rliable's
    ``StratifiedIndependentBootstrap``). rliable's bootstrap resamples here; the statistic on each
    resample is ours (equal to rliable's, tested above): rliable's own, one SciPy Mann–Whitney test
    per task and resample, takes 40 s for 2,000 resamples."""
    x, y = scores(0), scores(1, runs=8, loc=0.5)
    m, ours = st.probability_of_improvement_ci(tasks(x), tasks(y))
    theirs = rliable_ci([x, y], lambda a, b: st.probability_of_improvement(tasks(a), tasks(b)))
    assert ours.lo < m < ours.hi and close(ours, theirs), (ours, theirs)
    _, same = st.probability_of_improvement_ci(tasks(x), tasks(x))
    assert same.lo < 0.5 < same.hi


def test_the_performance_profile_equals_rliables() -> None:
    x, taus = scores(0), np.array([0.0, 0.3, 0.6, 0.9])
    np.random.seed(0)
    theirs, _ = rly.create_performance_profile({"x": x}, taus, reps=20)
    assert list(st.performance_profile(tasks(x), taus)[0]) == pytest.approx(list(theirs["x"]), abs=1e-12)


def test_an_unknown_aggregate_is_refused_with_its_name() -> None:
    with pytest.raises(ValueError, match="aggregate 'IQR' is unknown: use one of IQM, mean"):
        st.aggregate_ci([[0.1, 0.2]], "IQR")
