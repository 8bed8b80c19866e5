"""The ranked leaderboard: IQM over tasks with its stratified interval, rliable's optimality gap and
probability of improvement over BC, gap closed per regime, paired wins against BC; and `alice-il leaderboard` over the shipped rows plus the store's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from alice_il import cli
from alice_il.experiments.leaderboard import ranked

TASKS = {"mountaincar/goldilocks": ("MountainCar-v0", -150.0, -100.0), "acrobot/goldilocks": ("Acrobot-v1", -180.0, -95.0)}


def _rows(tasks: dict[str, tuple[str, float, float]] = TASKS) -> list[dict]:
    """BC, DAgger and a method halfway between them on each task (two Goldilocks presets), 6 seeds,
    plus the expert."""
    rng = np.random.default_rng(0)
    rows = []
    for preset, (env, bc, dagger) in tasks.items():
        for algo, mean in (("bc", bc), ("dagger", dagger), ("mine:algo", (bc + dagger) / 2), ("expert", dagger + 5)):
            for seed in range(6):
                ret = mean + float(rng.normal(0, 1.0))
                rows.append({"env": env, "preset": preset, "algo": algo, "seed": seed, "demos": 25, "params": {},
                             "return_mean": ret, "normalized_score": (ret + 500) / 500, "mismatch": 0.1,
                             "expert_queries": 1000 if algo == "dagger" else 0, "wall_s": 2.0,
                             "config": {"env": env, "preset": preset, "algo": algo, "seed": seed, "demos": 25}})
    return rows


def test_the_ranking_orders_by_iqm_and_reads_gap_closed_and_wins_right() -> None:
    lines = ranked(_rows())
    table = [line for line in lines if line.startswith("| ") and not line.startswith("| rank")]
    assert [line.split(" | ")[1] for line in table] == ["`dagger`", "`mine:algo`", "`bc`"]  # the expert is an anchor
    cells = {line.split(" | ")[1]: line.split(" | ") for line in table}
    head = next(line for line in lines if line.startswith("| rank")).split(" | ")
    gap, vs = head.index("gap closed, goldilocks"), head.index("vs BC: above / below / paired")
    assert abs(float(cells["`mine:algo`"][gap].split()[0]) - 0.5) < 0.05  # halfway, up to the seeds' noise
    assert cells["`dagger`"][gap] == "1.00 (2)"
    assert cells["`mine:algo`"][vs] == "2 / 0 / 2" and cells["`bc`"][vs] == "—"
    assert cells["`dagger`"][head.index("expert queries per seed")] == "1000"


def test_a_task_without_a_gap_to_close_stays_out_of_gap_closed() -> None:
    """cartpole/easy with DAgger 0.002 above BC in normalised score and a method 0.3 below BC: its
    ratio (about −150) would be noise."""
    tasks = {**TASKS, "cartpole/easy": ("CartPole-v1", 499.0, 500.0)}
    rows = [r for r in _rows(tasks) if r["preset"] != "cartpole/easy" or r["algo"] != "mine:algo"]
    rows += [{**r, "algo": "mine:algo", "return_mean": 350.0, "normalized_score": 0.7,
              "config": {**r["config"], "algo": "mine:algo"}}
             for r in _rows(tasks) if r["preset"] == "cartpole/easy" and r["algo"] == "bc"]
    lines = ranked(rows)
    head = next(line for line in lines if line.startswith("| rank")).split(" | ")
    cells = {line.split(" | ")[1]: line.split(" | ") for line in lines if line.startswith("| ") and "rank" not in line}
    assert "gap closed, easy" not in head  # no Easy task has a gap: no column of noise
    assert cells["`mine:algo`"][head.index("gap closed, goldilocks")].endswith("(2)")
    assert "at least 0.05 above BC's" in lines[0]


def test_the_ranking_gives_rliables_optimality_gap_and_probability_of_improvement_over_bc() -> None:
    rows = _rows()
    lines = ranked(rows)
    head = next(line for line in lines if line.startswith("| rank")).split(" | ")
    cells = {line.split(" | ")[1]: line.split(" | ") for line in lines if line.startswith("| ") and "rank" not in line}
    gap, poi = head.index("optimality gap [95% CI]"), head.index("P(improvement vs BC) [95% CI]")
    bc = np.array([r["normalized_score"] for r in rows if r["algo"] == "bc"])
    assert cells["`bc`"][gap].startswith(f"{np.maximum(1 - bc, 0).mean():.3f} [")
    # every DAgger run beats every BC run on both tasks (means 25 and 85 apart, noise 1): P = 1, CI [1, 1]
    assert cells["`dagger`"][poi] == "1.00 [1.00, 1.00]" and cells["`bc`"][poi] == "—"
    assert "P(improvement vs BC), the probability that a run of the method beats a run of BC" in lines[0]


def test_the_leaderboard_command_joins_shipped_and_stored_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))
    assert cli.main(["leaderboard", "--suite", "quick", "--out", str(tmp_path / "lb.md")]) == 0
    page = (tmp_path / "lb.md").read_text()
    assert "## quick" in page and "| rank | method |" in page and "`bc`" in page and "`dagger`" in page
    # the quick suite has two tasks: its performance profile is drawn beside the page and linked from it
    assert "](assets/results/quick-profile.png)" in page
    assert (tmp_path / "assets" / "results" / "quick-profile.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["leaderboard", "--suite", "nope"]) == 2
    assert "no shipped or stored rows belong to it" in capsys.readouterr().err


def test_the_zero_query_section_names_the_best_method_per_goldilocks_task_or_says_none() -> None:
    from alice_il.experiments.leaderboard import zero_query

    rows = _rows()
    for r in [r for r in rows if r["algo"] == "mine:algo"]:  # a second zero-query method, at BC's level
        rows.append({**r, "algo": "flat:algo", "return_mean": r["return_mean"] - (TASKS[r["preset"]][2] - TASKS[r["preset"]][1]) / 2,
                     "config": {**r["config"], "algo": "flat:algo"}})
    lines = zero_query(rows)
    table = {line.split(" | ")[0][2:]: line.split(" | ") for line in lines if line.startswith("| ") and "Goldilocks task" not in line}
    assert set(table) == set(TASKS)
    for cells in table.values():
        assert cells[1] == "`mine:algo`" and abs(float(cells[2].split()[0]) - 0.5) < 0.05 and cells[4] == "2"
        assert "tells from 0" in cells[5] and not cells[5].startswith("none")
    only_flat = [r for r in rows if r["algo"] != "mine:algo"]
    answers = [line.split(" | ")[5] for line in zero_query(only_flat) if line.startswith("| ") and "Goldilocks task" not in line]
    assert answers and all(a.startswith("none closes") for a in answers)  # said plainly where none does
    easy = [{**r, "preset": "cartpole/easy", "config": {**r["config"], "preset": "cartpole/easy"}} for r in rows]
    assert zero_query(easy) == []  # the question is asked of the Goldilocks regime only


def test_the_zero_query_section_leaves_bc_h_out() -> None:
    """BC+H is BC on a view with history, not a zero-query method: above BC, it is still not named."""
    from alice_il.experiments.leaderboard import zero_query

    rows = [r for r in _rows() if r["algo"] != "mine:algo"]
    for r in [r for r in rows if r["algo"] == "dagger"]:
        rows.append({**r, "algo": "bc-h", "expert_queries": 0, "config": {**r["config"], "algo": "bc-h"}})
    assert zero_query(rows) == []
    rows += [{**r, "algo": "mine:algo", "config": {**r["config"], "algo": "mine:algo"}} for r in rows if r["algo"] == "bc"]
    table = [line.split(" | ") for line in zero_query(rows) if line.startswith("| ") and "Goldilocks task" not in line]
    assert table and all(cells[1] == "`mine:algo`" and cells[4] == "1" for cells in table)
