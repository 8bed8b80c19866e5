"""The report's plots as a reader expects them, read off the matplotlib figures (``plots.figures``):
returns as points with intervals (they can be negative), whole-number ticks on rounds and
iterates, and a note where a normalised score exceeds 1."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer
from matplotlib.patches import Rectangle

from alice_il.experiments import plots
from test_report import curve_rows, mk, task_rows


@pytest.fixture
def figs() -> Iterator[Any]:
    made: list[Any] = []

    def draw(rows: list[dict[str, Any]]) -> dict[str, Any]:
        out = dict(plots.figures(rows))
        made.extend(out.values())
        return out

    yield draw
    import matplotlib.pyplot as plt

    for f in made:
        plt.close(f)


def test_negative_returns_are_points_with_intervals_not_bars_from_zero(figs: Any) -> None:
    """A Pendulum-like task (returns around −150): bars hanging from 0 made BC's −160 look larger than
    DAgger's −140; the return plot draws points with their intervals instead."""
    rows = [mk("bc", s, -160.0 + 3 * s) for s in range(5)] + [mk("dagger", s, -140.0 + 2 * s) for s in range(5)]
    out = figs(rows)
    ax = out["returns.png"].axes[0]
    assert not [p for p in ax.patches if isinstance(p, Rectangle)]
    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    assert len(bars) == 1 and list(bars[0].lines[0].get_ydata()) == pytest.approx([-154.0, -136.0])
    assert ax.get_ylim()[1] < 0  # the axis is not stretched to 0
    assert [p for p in out["mismatch.png"].axes[0].patches if isinstance(p, Rectangle)]  # a fraction keeps its bars


def test_rounds_and_iterates_are_ticked_at_whole_numbers(figs: Any) -> None:
    """Three DAgger rounds were ticked 1.00, 1.25, 1.50, …: there is no round 1.25."""
    curves = {name: f for name, f in figs(curve_rows()).items() if name.startswith("curves_")}
    assert curves
    for f in curves.values():
        f.canvas.draw()
        for ax in f.axes:
            lo, hi = ax.get_xlim()
            ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
            assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks), ticks


def _texts(fig: Any) -> str:
    return " ".join(t.get_text() for ax in fig.axes for t in ax.texts) + " ".join(t.get_text() for t in fig.texts)


def test_the_profile_notes_normalised_scores_above_one(figs: Any) -> None:
    """A learner scored 1.08 against an expert "= 1": the profile says why a score can exceed 1."""
    rows = task_rows()
    assert "exceed 1" not in _texts(figs(rows)["profile.png"])
    rows += [mk("dagger", s, 500.0, ns=v) for s, v in enumerate([1.08, 0.99, 1.0, 0.97, 1.02])]
    rows += [mk("dagger", s, 500.0, ns=0.9, preset="cartpole/goldilocks", noise=0.3, hide=(1,)) for s in range(5)]
    text = _texts(figs(rows)["profile.png"])
    assert "2 of 20 normalised scores exceed 1 (largest 1.080)" in " ".join(text.split())
    assert "separate evaluation sample" in " ".join(text.split())
    assert plots.above_one_note([np.nan, 1.2, 0.5]).startswith("1 of 2 normalised scores exceed 1 (largest 1.200)")
