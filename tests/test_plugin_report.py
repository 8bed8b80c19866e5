"""A plug-in's report reads right: the algorithm by its registered name (its import path in a
footnote), the budget each algorithm ran as its rows record it, its training history plotted, the
aggregates ranked by IQM; and ``--report-only`` and ``leaderboard`` render it from the stored rows
alone, without the plug-in's code."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from alice_il import cli
from alice_il.experiments import leaderboard, logs, report
from alice_il.experiments.config import RunConfig, to_dict
from alice_il.experiments.store import Store, row_digest

#: A BC wrapper registered as ``named-bc``: its own step budget (the run's ``steps`` is not read),
#: stated in its row info, and BC's training history.
PLUGIN = '''
from dataclasses import dataclass, replace

from alice_il.algorithms import api, bc

__version__ = "0.1"


@dataclass(frozen=True)
class Config:
    steps: int = 120
    """Optimisation steps of its BC fit."""


@api.algorithm("named-bc", config=Config, needs={"demos"})
def algorithm(task: api.TrainInputs, cfg: Config) -> api.TrainResult:
    """BC with its own number of optimisation steps."""
    learner = replace(task.bc, fit=replace(task.bc.fit, steps=cfg.steps, eval_every=40))
    res = bc.train(replace(task, bc=learner), api.NoConfig())
    return api.TrainResult([api.Trained(t.policy, {"steps": cfg.steps}) for t in res.members], res.history)
'''
SUITE = """kind = "study"
description = "a plug-in beside BC on two settings"
seeds = 2

[defaults]
env = "CartPole-v1"
demos = 2
steps = 50
eval_episodes = 2
heldout = 1
hidden = [8]

[[grid]]
preset = ["cartpole/easy", "cartpole/hard"]
algo = ["bc", "named_bc_plugin:algorithm"]
"""
PATH = "named_bc_plugin:algorithm"


def table(md: str, heading: str) -> list[list[str]]:
    """The cells of the data rows of the first table after ``heading``."""
    lines = md.split(heading, 1)[1].split("\n## ", 1)[0].splitlines()
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines if ln.startswith("| ") and "---" not in ln][1:]


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The suite run once through ``bench`` with the plug-in importable (its workers too)."""
    root = tmp_path_factory.mktemp("plugrep")
    (root / "plug").mkdir()
    (root / "plug" / "named_bc_plugin.py").write_text(PLUGIN)
    (root / "plugrep.toml").write_text(SUITE)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ALICE_IL_DATA", str(root / "data"))
        mp.setenv("PYTHONPATH", str(root / "plug"))
        mp.syspath_prepend(str(root / "plug"))
        assert cli.main(["bench", str(root / "plugrep.toml"), "--workers", "1", "--quiet", "--out", str(root / "out")]) == 0
    sys.modules.pop("named_bc_plugin", None)
    return root


def test_the_report_names_the_plugin_states_its_budget_plots_its_history_and_ranks(made: Path) -> None:
    md = (made / "out" / "report.md").read_text()
    assert PATH not in md.split("## What was run")[1].split("* **Plug-ins**")[0]  # by name above the footnote
    assert "* **Plug-ins**: `named-bc` is the plug-in `named_bc_plugin:algorithm` (version 0.1; source digest" in md
    assert [r[3] for r in table(md, "## Results per configuration")].count("named-bc") == 2
    assert PATH not in "".join(md.split("## Results per configuration")[1:])
    # the budget each ran, from the rows: BC the run's 50 steps, the plug-in its own 120 (not the suite's 50)
    assert "bc: 50 optimisation steps per fit; named-bc: 120 optimisation steps per seed" in md
    for preset in ("easy", "hard"):
        png = made / "out" / f"history_CartPole-v1_cartpole_{preset}_2demos.png"
        assert png.stat().st_size > 1000 and f"`{png.name}`" in md
    agg = table(md, "## Aggregates over 2 tasks")
    assert sorted(r[0] for r in agg) == ["bc", "named-bc"]
    assert [float(r[3]) for r in agg] == sorted((float(r[3]) for r in agg), reverse=True)
    store = Store(made / "data" / "results.sqlite", read_only=True)
    rows = store.rows("plugrep")
    store.close()
    mine = [r for r in rows if r["algo"] == PATH]
    assert len(mine) == 4 and all(r["algo_name"] == "named-bc" and r["algo_needs"] == ["demos"] for r in mine)
    assert all([p["step"] for p in r["train_history"]] == [40, 80, 120] for r in mine)
    assert all(r["row_digest"] == row_digest(r) for r in mine)  # the content hash covers the new fields
    assert not any(k in r for r in rows if r["algo"] == "bc" for k in ("algo_name", "train_history"))  # as they were


def test_report_only_and_the_leaderboard_render_the_plugin_without_its_code(
        made: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(made / "data"))
    monkeypatch.delenv("PYTHONPATH", raising=False)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(made / "plug")])
    sys.modules.pop("named_bc_plugin", None)
    importlib.invalidate_caches()
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("named_bc_plugin")
    out = made / "again"
    assert cli.main(["bench", str(made / "plugrep.toml"), "--report-only", "--quiet", "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert [r[3] for r in table(md, "## Results per configuration")].count("named-bc") == 2
    assert "4 of 8 rows are of plug-ins not importable here** (`named-bc`)" in md and "Partial report" not in md
    assert "named-bc: 120 optimisation steps per seed" in md and (out / "history_CartPole-v1_cartpole_hard_2demos.png").exists()
    capsys.readouterr()
    assert cli.main(["leaderboard", "--suite", "plugrep", "--out", str(made / "leaderboard.md")]) == 0
    page = capsys.readouterr().out
    ranked = [r for r in table(page, "## plugrep") if r[0].isdigit()]
    assert sorted(r[1] for r in ranked) == ["`bc`", "`named-bc`"]
    assert "* **Plug-ins**: `named-bc` is the plug-in `named_bc_plugin:algorithm`" in page


# -- on rows made by hand ----------------------------------------------------------------------------


def mk(algo: str, seed: int, ns: float, preset: str, **info: Any) -> dict[str, Any]:
    c = RunConfig(algo=algo, seed=seed, preset=preset)
    return {"env": c.env, "algo": algo, "seed": seed, "demos": c.demos, "return_mean": 20 + 480 * ns,
            "expert_return_mean": 500.0, "random_return_mean": 20.0, "normalized_score": ns, "mismatch": 0.1,
            "expert_queries": 0, "noise": c.noise, "hide": list(c.hide), "history": 0, "hidden": list(c.hidden),
            "max_steps": c.max_steps, "preset": preset, "params": {}, "config": to_dict(c), **info}


def test_every_aggregate_table_is_ranked_by_iqm_ties_in_registry_order() -> None:
    scores = {"bc": 0.2, "dagger": 0.9, "mod:late": 0.5, "alice": 0.2}  # registry order: bc, dagger, alice; plug-ins last
    rows = [mk(a, s, v + 0.01 * s, p, **({"algo_name": "late"} if ":" in a else {}))
            for a, v in scores.items() for p in ("cartpole/easy", "cartpole/hard") for s in range(3)]
    agg = [r[0] for r in table(report.markdown(rows, "t"), "## Aggregates over 2 tasks")]
    assert agg == ["dagger", "late", "bc", "alice"]  # bc and alice tie: registry order
    board = [r[1] for r in table("## x\n" + "\n".join(leaderboard.ranked([{**r, "suites": ["x"]} for r in rows])), "## x")]
    assert board == ["`dagger`", "`late`", "`bc`", "`alice`"]


def test_rows_without_the_new_fields_fall_back_and_a_builtin_name_is_not_taken() -> None:
    old = [mk("mod:algo", s, 0.5, p) for s in range(2) for p in ("cartpole/easy", "cartpole/hard")]
    clash = [mk("other:bc", s, 0.4, p, algo_name="bc", steps=10) for s in range(2) for p in ("cartpole/easy", "cartpole/hard")]
    md = report.markdown(old + clash + [mk("bc", s, 0.3, p) for s in range(2) for p in ("cartpole/easy", "cartpole/hard")], "t")
    assert sorted({r[3] for r in table(md, "## Results per configuration")}) == ["bc", "mod:algo", "other:bc"]
    assert "mod:algo: no budget in its rows" in md and "other:bc: 10 optimisation steps per seed" in md
    assert "`mod:algo` is a plug-in" in md and "history_" not in md


def test_a_row_carries_its_seeds_history_thinned_to_a_bound() -> None:
    hist = [{"seed": s, "member": s, "round": i, "loss": float(i), "ok": True, "note": "x", "bad": float("nan")}
            for i in range(500) for s in (0, 1)] + [{"step": 7, "shared": 1.0}]
    mine = logs.member_history(hist, 1)
    assert len(mine) == logs.ROW_HISTORY_POINTS and mine[0] == {"round": 0, "loss": 0.0, "bad": None}
    assert mine[-1] == {"step": 7, "shared": 1.0}  # a row without a seed belongs to every seed; the last is kept
    assert np.all(np.diff([p["loss"] for p in mine[:-1]]) > 0)
