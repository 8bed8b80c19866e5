"""Reports: one group per configuration, a header from the rows, library intervals with the method
named (``alice_il.stats``), gap closed, IQM / performance profiles, learning curves, the
algorithms' own sections and roles from the registry, and ``alice-il results``."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats

from alice_il import cli
from alice_il import stats as st
from alice_il.algorithms import api
from alice_il.experiments import groups, plots, report, tables
from alice_il.experiments.config import RunConfig, to_dict
from alice_il.experiments.store import Store


def mk(algo: str, seed: int, ret: float, mm: float = 0.1, *, ns: float | None = None, info: dict[str, Any] | None = None,
       **cfg: Any) -> dict[str, Any]:
    """A results row as the runner writes it (the config from a real ``RunConfig``)."""
    c = RunConfig(algo=algo, seed=seed, **cfg)
    return {"env": c.env, "algo": algo, "seed": seed, "demos": c.demos, "return_mean": ret, "return_std": 0.0,
            "expert_return_mean": 500.0, "random_return_mean": 20.0,
            "normalized_score": (ret - 20.0) / 480.0 if ns is None else ns, "mismatch": mm, "heldout_error": 0.05,
            "expert_queries": 0, "noise": c.noise, "hide": list(c.hide), "history": c.effective_history,
            "hidden": list(c.hidden), "max_steps": c.max_steps, "preset": c.preset, "params": dict(c.params),
            "config": to_dict(c), **(info or {})}


def table_rows(md: str, section: str) -> list[list[str]]:
    """The data rows (cells) of the first table after the heading ``section``."""
    part = md.split(section, 1)[1]
    lines = [ln for ln in part.splitlines() if ln.startswith("| ")]
    out, started = [], False
    for ln in part.splitlines():
        if ln.startswith("|---"):
            started = True
            continue
        if started and not ln.startswith("|"):
            break
        if started:
            out.append([c.strip() for c in ln.strip("|").split("|")])
    assert lines, section
    return out


# -- grouping ----------------------------------------------------------------------------------------


def sweep_rows() -> list[dict[str, Any]]:
    rows = []
    for steps in (200, 2000):
        for lr in (1e-3, 1e-2):
            for seed in (0, 1):
                rows.append(mk("bc", seed, 100 + steps / 10 + 1000 * lr + seed, steps=steps, lr=lr))
    return rows


def test_a_two_by_two_sweep_reports_one_row_per_configuration(tmp_path: Path) -> None:
    rows = sweep_rows()
    md = report.markdown(rows, "sweep")
    head = next(ln for ln in md.splitlines() if ln.startswith("| env | setting | demos | algo |"))
    assert head.startswith("| env | setting | demos | algo | lr | steps | seeds |")
    body = table_rows(md, "## Results per configuration")
    assert len(body) == 4 and all(r[6] == "2" for r in body), body
    assert {(r[4], r[5]) for r in body} == {("0.001", "200"), ("0.01", "200"), ("0.001", "2000"), ("0.01", "2000")}
    # each configuration's own mean (steps 2000, lr 0.01: 100 + 200 + 10 + seed -> 310.5)
    assert next(r for r in body if r[4:6] == ["0.01", "2000"])[8].startswith("310.5 ± 0.7")
    assert "| 8 |" not in md
    report.write_csv(rows, tmp_path / "results.csv")
    got = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert len(got) == 8 and {"steps", "lr", "config_id"} <= set(got[0])
    assert sorted({(r["steps"], r["lr"]) for r in got}) == [("200", "0.001"), ("200", "0.01"), ("2000", "0.001"),
                                                          ("2000", "0.01")]
    assert len({r["config_id"] for r in got}) == 4
    assert "`lr` ∈ {0.001, 0.01}; `steps` ∈ {200, 2000}" in md


def test_params_are_compared_by_key_and_fields_the_labels_tell_apart_get_no_column() -> None:
    rows = [mk("dagger", s, 300 + s, params={"rounds": r}) for r in (3, 10) for s in (0, 1)]
    rows += [mk("bc", s, 200 + s) for s in (0, 1)]
    an = report.Analysis(rows)
    assert len(an.groups) == 3 and "params.rounds" in an.varying and an.extra == []
    assert [g.label for g in an.groups] == ["bc", "dagger[rounds=10]", "dagger[rounds=3]"]
    with_csv = report.csv_fields(rows)
    assert "params.rounds" in with_csv
    # BC has no `rounds`: the header says so rather than list only the values set
    assert "`params.rounds` ∈ {3, 10, unset}" in "\n".join(report.what_was_run(an))


# -- the header --------------------------------------------------------------------------------------


def test_the_header_comes_from_the_rows_run_not_from_the_suite_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    suite = tmp_path / "report_header.toml"
    suite.write_text('description = "CartPole, 3 seeds, a 300-step budget."\nseeds = 3\n'
                     '[defaults]\ndemos = 3\nsteps = 300\neval_episodes = 3\nheldout = 1\n'
                     '[[grid]]\nenv = "CartPole-v1"\nalgo = ["expert", "bc"]\nlr = [0.001, 0.01]\n')
    out = tmp_path / "out"
    assert cli.main(["bench", str(suite), "--out", str(out), "--quiet", "--workers", "1", "--seeds", "2",
                     "--set", "steps=120", "--set", "eval_episodes=2"]) == 0
    md = (out / "report.md").read_text()
    header = md.split("## About this suite")[0]
    assert "8 rows, 4 configurations**; seeds 0, 1 (2 per configuration)" in header
    assert "120 optimisation steps per fit, 3 demonstrations (+ 1 held-out trajectories), 2 evaluation episodes" in header
    assert "`lr` ∈ {0.001, 0.01}" in header and "`hidden` = [64]" in header and "`batch_size` = 256" in header
    assert "Student t interval" in header and "Warning: few seeds" in header
    assert "300 optimisation steps" not in header and "seeds 0, 1, 2" not in header and "CartPole, 3 seeds, a 300-step budget." in md  # the file's prose, labelled as such
    body = table_rows(md, "## Results per configuration")
    # sorted by lr, then registry order (api.order; which of expert and bc comes first depends on import order)
    assert [r[4] for r in body] == ["0.001", "0.001", "0.01", "0.01"]
    assert sorted(r[3:6] for r in body) == [["bc", "0.001", "2"], ["bc", "0.01", "2"], ["expert", "0.001", "2"],
                                            ["expert", "0.01", "2"]]
    got = list(csv.DictReader((out / "results.csv").open()))
    assert "lr" in got[0] and "steps" not in set(got[0]) - set(report.CSV_FIELDS) and len(got) == 8

    # alice-il results: the suite's stored rows, flattened
    capsys.readouterr()
    assert cli.main(["results", "--suite", "report_header", "--json"]) == 0
    flat = json.loads(capsys.readouterr().out)
    assert len(flat) == 8 and all(r["steps"] == 120 and r["eval_episodes"] == 2 for r in flat)
    assert {(r["algo"], r["lr"]) for r in flat} == {("expert", 0.001), ("expert", 0.01), ("bc", 0.001), ("bc", 0.01)}
    assert "config" not in flat[0] and {"return_mean", "config_id", "code_digest"} <= set(flat[0])
    assert cli.main(["results", "--suite", "report_header", "--json", "--where", "algo=bc", "--where", "lr=0.01"]) == 0
    sel = json.loads(capsys.readouterr().out)
    assert sorted((r["algo"], r["lr"], r["seed"]) for r in sel) == [("bc", 0.01, 0), ("bc", 0.01, 1)]
    assert cli.main(["results", "--suite", "report_header", "--csv", "--where", "seed=1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5 and lines[0].startswith("env,preset,algo,seed,")
    assert cli.main(["results", "--suite", "report_header"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].split()[:5] == ["config_id", "env", "setting", "algo", "lr"] and len(text.splitlines()) == 9
    assert cli.main(["results", "--suite", "no-such-suite"]) == 2
    assert "no stored rows belong to it" in capsys.readouterr().err
    assert cli.main(["results", "--where", "stepz=1"]) == 2
    assert "--where stepz: no stored row has this field" in capsys.readouterr().err
    store = Store()
    try:
        cols = store.to_dataframe("report_header")
    finally:
        store.close()
    if isinstance(cols, dict):  # pandas is not installed here; with it, a DataFrame of the same columns
        assert len(cols["seed"]) == 8 and sorted(set(cols["lr"])) == [0.001, 0.01]


# -- intervals ---------------------------------------------------------------------------------------


def test_intervals_come_from_scipy_with_the_method_named() -> None:
    x = np.array([3.0, 5.0, 4.0, 8.0, 6.0, 7.0])
    c = st.interval(x)
    ref = stats.bootstrap((x,), np.mean, method="BCa", n_resamples=st.N_RESAMPLES, **st.rng_kw(0))
    assert c.method == "BCa" and (c.lo, c.hi) == pytest.approx(tuple(ref.confidence_interval))
    small = np.array([3.0, 5.0, 4.0])
    t = st.interval(small)
    assert t.method == "t" and (t.lo, t.hi) == pytest.approx(stats.t.interval(0.95, 2, loc=4.0, scale=stats.sem(small)))
    same = st.interval(np.full(6, 2.5))  # BCa cannot: the t interval, [2.5, 2.5]
    assert same.method == "t" and (same.lo, same.hi) == (2.5, 2.5)
    assert st.interval([1.0]).method == "—"
    assert st.std([1.0, 3.0]) == pytest.approx(math.sqrt(2))  # ddof = 1
    assert st.bootstrap_ci(x) == (c.lo, c.hi)
    assert report.interval is st.interval  # the report's names stay importable


def few_rows() -> list[dict[str, Any]]:
    return [mk("bc", s, 200 + 10 * s) for s in range(3)] + [mk("dagger", s, 300 + 7 * s) for s in range(3)]


def many_rows() -> list[dict[str, Any]]:
    return [mk("bc", s, 200 + 10 * s) for s in range(6)] + [mk("dagger", s, 300 + (s * 7) % 5) for s in range(6)]


def test_few_seeds_are_warned_about_and_every_caption_names_its_method() -> None:
    md = report.markdown(few_rows(), "few")
    assert "⚠ Warning: few seeds.** 2 of 2 configurations have fewer than 5 seeds (3)" in md
    assert "t₀.₉₇₅ = 4.3" in md
    body = table_rows(md, "## Results per configuration")
    assert all(r[5] == "t ⚠" for r in body)
    captions = [ln for ln in md.splitlines() if ln.startswith("*") and "95% CI:" in ln]
    assert len(captions) >= 3 and all("Student t interval" in c or "delta-method" in c for c in captions)
    # std with ddof = 1: bc's returns 200, 210, 220 -> 10.0
    assert next(r for r in body if r[3] == "bc")[6] == "210.0 ± 10.0"
    md = report.markdown(many_rows(), "many")
    assert "Warning: few seeds" not in md
    assert all(r[5] == "BCa" for r in table_rows(md, "## Results per configuration"))
    assert "BCa bootstrap of the mean over seeds (scipy.stats.bootstrap, 10,000 resamples)" in md
    comp = table_rows(md, "## Paired comparison against BC")
    assert comp[0][3] == "dagger" and comp[0][5] == "BCa" and comp[0][8] == "1.00"  # wins vs BC: 6 of 6 seeds


def test_the_per_seed_win_fraction_is_called_wins_vs_bc_not_a_probability_of_improvement() -> None:
    """A reader who knows rliable read the paired table's "P(improvement)" as Agarwal et al.'s
    probability of improvement; it is the fraction of common seeds won, so it is named for that."""
    rows = [mk("bc", s, 200.0 + s) for s in range(6)] + [mk("dagger", s, 200.0 + s + (1 if s < 4 else -1))
                                                          for s in range(6)]
    md = report.markdown(rows, "wins")
    section = md.split("## Paired comparison against BC", 1)[1].split("\n## ", 1)[0]
    head = next(ln for ln in section.splitlines() if ln.startswith("| env"))
    assert "| wins vs BC |" in head and "P(improvement" not in section.replace("not the probability of improvement", "")
    assert table_rows(md, "## Paired comparison against BC")[0][8] == f"{4 / 6:.2f}"  # 4 of the 6 seeds


# -- gap closed --------------------------------------------------------------------------------------


def gap_rows(n: int, *, reference: bool = False) -> list[dict[str, Any]]:
    rows = []
    for s in range(n):
        b = 100.0 + 10 * s
        d = b + 200 + (5 if s % 2 else -5)  # DAgger: +200 on average
        a = b + 100 + (3 if s % 3 == 0 else -1.5) * (1 if n > 3 else 0)  # half the gap on average
        rows += [mk("bc", s, b, 0.4), mk("dagger", s, d, 0.2), mk("alice-cov", s, a, 0.3),
                 mk("expert", s, 500.0, 0.0)]
        if reference:  # two DAgger configurations: the marked one is the reference
            rows.append(mk("dagger", s, b + 400, 0.1, params={"rounds": 10, "reference": True}))
    return rows


def test_gap_closed_on_known_values() -> None:
    bc = {s: 100.0 + s for s in range(6)}
    dag = {s: 300.0 + s + (4 if s % 2 else -4) for s in range(6)}
    alg = {s: 200.0 + s + (2 if s % 3 else -4) for s in range(6)}
    g = st.gap_closed(alg, bc, dag)
    assert g is not None and g["n"] == 6 and g["method"] == "BCa-paired"
    assert g["value"] == pytest.approx((np.mean(list(alg.values())) - 102.5) / (np.mean(list(dag.values())) - 102.5))
    assert g["value"] == pytest.approx(0.5) and g["lo"] < 0.5 < g["hi"] and g["hi"] - g["lo"] < 0.2
    small = st.gap_closed({s: alg[s] for s in range(3)}, bc, dag)
    assert small is not None and small["method"] == "t-delta" and small["n"] == 3
    assert math.isnan(st.gap_closed(alg, bc, bc)["value"])  # DAgger = BC: no gap to close

    md = report.markdown(gap_rows(6), "gap")
    ref = table_rows(md, "Reference points per setting")
    assert len(ref) == 1 and ref[0][3] == "dagger (the setting's DAgger)" and ref[0][5].startswith("+200.0 [")
    assert ref[0][7] == f"{200 / (500 - 125):.2f}"  # DAgger's recovery: (DAgger − BC) / (expert − BC)
    rows = table_rows(md, "Gap closed per configuration")
    assert [r[3] for r in rows] == ["alice-cov"]
    assert rows[0][6] == "0.50" and rows[0][8] == "0.50" and rows[0][5] == "BCa-paired"  # return and mismatch

    md = report.markdown(gap_rows(6, reference=True), "gap")
    ref = table_rows(md, "Reference points per setting")
    assert ref[0][3] == "dagger[reference=True,rounds=10] (marked reference)"
    rows = {r[3]: r for r in table_rows(md, "Gap closed per configuration")}
    assert rows["alice-cov"][6] == "0.25" and rows["dagger"][6] == "0.50"  # measured against the marked DAgger
    assert "gap closed" in report.markdown(gap_rows(3), "few") and "t-delta ⚠" in report.markdown(gap_rows(3), "few")
    one = table_rows(report.markdown(gap_rows(1), "one"), "Reference points per setting")
    assert one[0][4] == "1" and one[0][5] == "— ‡"  # one common seed: counted, but no interval


def two_reference_rows() -> list[dict[str, Any]]:
    """Two settings: one with a plain DAgger, one with a DAgger marked reference beside it."""
    other = [{**r, "noise": 0.3, "config": {**r["config"], "noise": 0.3}} for r in gap_rows(6, reference=True)]
    return gap_rows(6) + other


def test_a_plain_dagger_stays_its_settings_reference_when_another_setting_marks_one() -> None:
    """A DAgger params key used in one setting (the marked reference there) must not make the plain
    DAgger of another setting look configured: each setting gets its own reference."""
    ref = {r[1]: r[3] for r in table_rows(report.markdown(two_reference_rows(), "two"), "Reference points per setting")}
    assert ref == {"default": "dagger (the setting's DAgger)",
                   "noise=0.3": "dagger[reference=True,rounds=10] (marked reference)"}


# -- aggregates over tasks ---------------------------------------------------------------------------


TASK_SCORES = {"default": [0.9, 1.0, 0.95, 0.85, 0.92], "cartpole/goldilocks": [0.4, 0.6, 0.5, 0.55, 0.45]}


def task_rows() -> list[dict[str, Any]]:
    """BC and the expert on two tasks (``TASK_SCORES``: BC's normalised scores)."""
    rows = []
    for preset, ns in TASK_SCORES.items():
        kw: dict[str, Any] = {} if preset == "default" else {"preset": preset, "noise": 0.3, "hide": (1,)}
        for s, v in enumerate(ns):
            rows += [mk("bc", s, 20 + 480 * v, ns=v, **kw), mk("expert", s, 500.0, ns=1.0, **kw)]
    return rows


def test_iqm_and_performance_profile_on_known_values(tmp_path: Path) -> None:
    assert st.iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # middle 50% of 1..8: 3, 4, 5, 6
    m, c = st.iqm_ci([np.full(4, 0.2), np.full(4, 0.8)])
    assert m == pytest.approx(0.5) and (c.lo, c.hi) == (pytest.approx(0.5), pytest.approx(0.5)) and c.method == "strat"
    m, c = st.iqm_ci([np.array([0.0, 0.1, 0.2, 0.3, 0.4]), np.array([0.6, 0.7, 0.8, 0.9, 1.0])])
    assert m == pytest.approx(stats.trim_mean(np.linspace(0, 1, 11)[[0, 1, 2, 3, 4, 6, 7, 8, 9, 10]], 0.25))
    assert c.lo < m < c.hi
    p, lo, hi = st.performance_profile([np.array([0.1, 0.5]), np.array([0.9, 1.0])], np.array([0.0, 0.5, 0.95]))
    assert list(p) == [1.0, 0.5, 0.25] and all(lo <= p) and all(p <= hi)

    rows = task_rows()
    md = report.markdown(rows, "tasks")
    agg = table_rows(md, "## Aggregates over 2 tasks")
    assert [r[0] for r in agg] == ["bc"] and agg[0][1:3] == ["2", "10"]  # the expert anchor is left out
    pooled = np.array(TASK_SCORES["default"] + TASK_SCORES["cartpole/goldilocks"])
    assert agg[0][3] == f"{stats.trim_mean(pooled, 0.25):.3f}" and agg[0][5] == f"{pooled.mean():.3f}"
    assert "stratified percentile bootstrap" in md
    assert agg[0][6] == f"{np.maximum(1 - pooled, 0).mean():.3f}" and agg[0][8:] == ["—", "—"]  # BC against itself
    assert "exceed 1" not in md
    paths = report.plot(rows, tmp_path)
    assert (tmp_path / "profile.png") in paths and (tmp_path / "profile.png").stat().st_size > 1000


def test_the_aggregates_give_the_optimality_gap_and_the_probability_of_improvement_over_bc() -> None:
    """Agarwal et al.'s two other aggregates beside the IQM: the optimality gap (a score above 1
    counts as 0) and P(improvement vs BC), every run against every run of BC on each task."""
    bc = {"default": [0.2, 0.4, 0.6, 0.8, 1.0], "cartpole/goldilocks": [0.1, 0.2, 0.3, 0.4, 0.5]}
    mine = {"default": [0.5, 0.7, 0.9, 1.1, 1.05], "cartpole/goldilocks": [0.0, 0.1, 0.2, 0.3, 0.4]}
    rows = []
    for preset in bc:
        kw: dict[str, Any] = {} if preset == "default" else {"preset": preset, "noise": 0.3, "hide": (1,)}
        for s in range(5):
            rows += [mk("bc", s, 100.0, ns=bc[preset][s], **kw), mk("dagger", s, 100.0, ns=mine[preset][s], **kw)]
    md = report.markdown(rows, "agg")
    agg = {r[0]: r for r in table_rows(md, "## Aggregates over 2 tasks")}
    runs = np.array(mine["default"] + mine["cartpole/goldilocks"])
    assert agg["dagger"][6] == f"{np.maximum(1 - runs, 0).mean():.3f}"  # 1.1 and 1.05 count 0, not −0.1, −0.05
    # P(mine > bc) over each task's 25 pairs: 19/25 on the first; (6 + 4 ties × ½)/25 on the second; mean 0.54
    assert agg["dagger"][8] == "0.54" and agg["bc"][8] == "—"
    lo, hi = (float(v) for v in agg["dagger"][9].strip("[] ⚠").split(","))
    assert lo < 0.54 < hi
    assert "2 of 20 normalised scores exceed 1 (largest 1.100): the expert and random reference returns come from " \
           "a separate evaluation sample" in md


# -- learning curves ---------------------------------------------------------------------------------


def curve_rows() -> list[dict[str, Any]]:
    rows = []
    for s in range(3):
        rows.append(mk("bc", s, 200.0 + s))
        rows.append(mk("dagger", s, 300.0, info={"round_returns": [220.0 + s, 260.0, 290.0 + s],
                                                  "round_mismatch": [0.3, 0.2, 0.1 + s / 100]}))
        rows.append(mk("alice-cov", s, 250.0, info={"iterate_returns": [200.0 + s, 230.0, 250.0, 240.0 - s]}))
    return rows


def test_learning_curves_per_setting(tmp_path: Path) -> None:
    rows = curve_rows()
    dagger = next(g for g in report.Analysis(rows).groups if g.algo == "dagger")
    x, mean, lo, hi = plots.curve(dagger, "round_returns")
    assert list(x) == [1, 2, 3] and mean[0] == pytest.approx(221.0) and lo[0] < 221 < hi[0] and lo[1] == hi[1] == 260
    md = report.markdown(rows, "curves")
    name = re.search(r"`(curves_[^`]+\.png)`", md)
    assert name is not None
    report.plot(rows, tmp_path)
    assert (tmp_path / name.group(1)).stat().st_size > 1000


def old_style_rows() -> list[dict[str, Any]]:
    return [{k: v for k, v in mk("bc", s, 100.0 + s).items() if k != "config"} for s in range(2)]


def test_old_style_rows_without_a_config_still_group() -> None:
    md = report.markdown(old_style_rows(), "old")
    assert "| CartPole-v1 | default | 25 | bc | 2 |" in md


def repeated_seed_rows() -> list[dict[str, Any]]:
    """Two BC seeds stored before ``checkpoint`` existed, then again (the later rows)."""
    old = [mk("bc", s, 100.0 + s) for s in range(2)]
    for r in old:
        del r["config"]["checkpoint"]  # a row stored before the field existed
    return old + [mk("bc", s, 200.0 + s) for s in range(2)]


def test_a_field_added_later_reads_as_its_default_and_a_repeated_seed_keeps_the_later_row() -> None:
    rows = repeated_seed_rows()
    an = report.Analysis(rows)
    assert len(an.groups) == 1 and an.groups[0].n == 2 and an.groups[0].duplicates == 2
    assert [r["return_mean"] for r in an.groups[0].rows] == [200.0, 201.0]
    assert "2 more rows repeated a configuration's seed" in report.markdown(rows, "t")


def continuous_rows() -> list[dict[str, Any]]:
    rows = []
    for preset, bc_ad in (("hopper/easy", 0.01), ("hopper/hard", 0.2)):
        for seed in range(5):
            for algo, ad in (("bc", bc_ad), ("dagger", 0.02)):
                rows.append(mk(algo, seed, 1000.0 + seed, 0.5, info={"action_distance": ad + 0.001 * seed},
                               preset=preset, env="Hopper-v5", hidden=(512, 512)))
    return rows


def test_continuous_rows_report_the_action_distance_beside_the_mismatch(tmp_path: Path) -> None:
    rows = continuous_rows()
    md = report.markdown(rows, "t")
    head = next(ln for ln in md.split("## Results per configuration", 1)[1].splitlines() if ln.startswith("| env"))
    cols = [c.strip() for c in head.strip("|").split("|")]
    cells = {(r[1], r[3]): r[cols.index("action distance")] for r in table_rows(md, "## Results per configuration")}
    assert cells[("hopper/hard", "bc")] == "0.2020 ± 0.0016" and cells[("hopper/easy", "dagger")] == "0.0220 ± 0.0016"
    glance = {r[1]: r for r in table_rows(md, "## Regimes at a glance")}
    assert "ad 0.202 [" in glance["hopper/hard"][3]
    assert glance["hopper/hard"][2].startswith("hard<br>diagnose: HARD, coverage")  # the preset's diagnose verdict
    report.write_csv(rows, tmp_path / "r.csv")
    assert "action_distance" in (tmp_path / "r.csv").read_text().splitlines()[0]
    discrete = report.markdown([mk("bc", s, 100.0) for s in range(5)], "t")
    assert "action distance" not in discrete


def iterate_rows() -> list[dict[str, Any]]:
    """BC, ALICE-Cov with iterates on 3 seeds, and ``alice`` on 2 (its forward candidate won seed 0)."""
    rows = [mk("bc", s, 300.0 + s) for s in range(3)]
    its = ([100.0, 200.0, 300.0], [150.0, 120.0, 110.0], [200.0, 250.0, 210.0])
    for s, (curve, sel) in enumerate(zip(its, (2, 0, 2))):
        rows.append(mk("alice-cov", s, 250.0 + s, info={"iterate_returns": list(curve), "selected_iterate": sel}))
    rows.append(mk("alice", 0, 400.0, info={"iterate_returns": [100.0, 90.0], "selected_iterate": 0, "candidate": "forward"}))
    rows.append(mk("alice", 1, 410.0, info={"iterate_returns": [100.0, 190.0], "selected_iterate": 1,
                                            "candidate": "iterative"}))
    return rows


def test_the_iterates_table_follows_an_iterative_method_from_its_start_to_the_returned_policy() -> None:
    md = report.markdown(iterate_rows(), "t")
    cells = {r[3]: r for r in table_rows(md, "## Iterates")}
    assert "bc" not in cells  # BC records no iterates
    cov = cells["alice-cov"]
    # seeds 3, BC 301, start mean(100, 150, 200), mean of the per-seed iterate means, mean of the best iterates,
    # returned 251; the start beat the later iterates on seed 1 only; selection returned the start once, the best twice
    assert cov[4:] == ["3", "301.0", "150.0", "182.2", "233.3", "251.0", "1/3", "1/3", "2/3"]
    # alice's forward win (seed 0) is not an iterate: left out of the selection counts
    assert cells["alice"][-2:] == ["0/1", "1/1"]
    assert cells["alice"][5] == "300.5"  # BC on alice's seeds 0 and 1 only
    assert "## Iterates" not in report.markdown([mk("bc", s, 300.0) for s in range(3)], "t")


def candidate_rows() -> list[dict[str, Any]]:
    """BC on 3 seeds and ``alice`` on 3: the forward candidate chosen, the α choice chosen, the gate fired."""
    def score(cov_t: float, cov_h: float, steps: float) -> dict[str, float]:
        return {"coverage_t": cov_t, "coverage_h": cov_h, "steps": steps, "rollout_return": 0.0}

    rows = [mk("bc", s, 300.0) for s in range(3)]
    # seed 0: the forward policy falls early, so coverage_t prefers it and coverage_h does not
    rows.append(mk("alice", 0, 500.0, info={"candidate": "forward", "alpha_selected": 0.5, "alpha_0.5_return": 900.0,
                                            "forward_return": 400.0, "forward_score": score(0.7, 0.14, 200.0),
                                            "iterative_score": score(0.5, 0.35, 700.0), "coverage_gate": False}))
    # seed 1: both rules pick the α choice
    rows.append(mk("alice", 1, 800.0, info={"candidate": "iterative", "alpha_selected": 0.0, "alpha_0_return": 800.0,
                                            "forward_return": 600.0, "forward_score": score(0.4, 0.4, 1000.0),
                                            "iterative_score": score(0.6, 0.6, 1000.0), "coverage_gate": False}))
    rows.append(mk("alice", 2, 300.0, info={"candidate": "iterative", "coverage_gate": True}))  # gated: no candidates
    return rows


def test_the_candidates_table_scores_each_rule_by_its_picks_on_the_80_percent_fits() -> None:
    md = report.markdown(candidate_rows(), "t")
    cells = next(r for r in table_rows(md, "## ALICE's candidates") if r[3] == "alice")
    # open seeds 2, gated 1, forward chosen 1/2, α choice mean(900, 800), forward mean(400, 600);
    # coverage_t picks forward once (returns 400, 800), coverage_h never (900, 800); the better of the two 850/2
    assert cells[4:] == ["2", "1", "1/2", "850.0", "500.0", "1/2", "600.0", "0/2", "850.0", "850.0", "850.0", "600.0"]
    # the refit table: the chosen candidate was the better one at 80% on seed 1 only; chosen mean(400, 800),
    # returned mean(500, 800); refit − 80%: +100 (forward, seed 0) and 0 (iterative, seed 1); α = 0 − BC on seed 1
    refit = next(r for r in table_rows(md, "*The refit, on the same open seeds") if r[3] == "alice")
    assert refit[4:8] == ["2", "1/2", "600.0", "650.0"]
    assert refit[8].startswith("+50.0 [") and refit[8].endswith("(1/2)")
    assert refit[9:] == ["+0.0 — (0/1)", "+100.0 — (1/1)", "+500.0 — (1/1)"]
    assert "## ALICE's candidates" not in report.markdown([mk("bc", s, 300.0) for s in range(3)], "t")


# -- the algorithms' own sections and the roles ------------------------------------------------------


def test_the_sections_of_the_algorithms_present_come_after_gap_closed_once_each() -> None:
    rows = iterate_rows() + candidate_rows()[3:] + [mk("dagger", s, 350.0 + s) for s in range(3)]
    an = report.Analysis(rows)
    # alice-cov and alice both declare the iterates section; alice adds its candidates
    assert report.algorithm_sections(an) == list(api.REGISTRY["alice"].report_sections)
    md = report.markdown(rows, "t")
    heads = [ln for ln in md.splitlines() if ln.startswith("## ")]
    at = {h.split(":")[0].split(" (")[0]: i for i, h in enumerate(heads)}
    assert at["## Gap closed"] < at["## Iterates"] < at["## ALICE's candidates"] < at["## Plots"]
    assert sum(h.startswith("## Iterates") for h in heads) == 1
    without_alice = report.markdown([r for r in rows if r["algo"] != "alice"], "t")
    assert "## Iterates" in without_alice and "## ALICE's candidates" not in without_alice  # alice-cov's section only
    assert report.algorithm_sections(report.Analysis([mk("bc", s, 300.0) for s in range(3)])) == []


def test_a_spec_contributes_its_section_where_its_rows_are(monkeypatch: pytest.MonkeyPatch) -> None:
    def mine(an: Any) -> list[str]:
        return ["", "## Mine", "", f"{len(an.groups)} configurations"]

    api.load_builtin()
    monkeypatch.setitem(api.REGISTRY, "dagger", dataclasses.replace(api.REGISTRY["dagger"], report_sections=(mine,)))
    md = report.markdown(gap_rows(6), "t")
    assert md.count("## Mine") == 1 and md.index("## Gap closed") < md.index("## Mine") < md.index("## Plots")
    assert "## Mine" not in report.markdown([mk("bc", s, 300.0) for s in range(3)], "t")  # no DAgger rows


def test_the_baseline_and_the_reference_are_roles_of_the_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    api.load_builtin()
    rows = gap_rows(6)
    monkeypatch.setitem(api.REGISTRY, "bc", dataclasses.replace(api.REGISTRY["bc"], role=""))
    monkeypatch.setitem(api.REGISTRY, "alice-cov", dataclasses.replace(api.REGISTRY["alice-cov"], role="baseline"))
    comp = table_rows(report.markdown(rows, "t"), "## Paired comparison against BC")
    assert {r[3] for r in comp} == {"bc", "dagger"}  # measured against alice-cov, the baseline now
    monkeypatch.setitem(api.REGISTRY, "expert", dataclasses.replace(api.REGISTRY["expert"], role=""))
    assert {r[3] for r in table_rows(report.markdown(rows, "t"), "## Paired comparison")} == {"bc", "dagger", "expert"}
    with pytest.raises(ValueError, match="unknown role"):
        api.algorithm("x", config=api.NoConfig, role="boss", register=False)


def test_the_report_names_no_algorithm() -> None:
    """The report's modules test no algorithm name: roles and sections come from the registry. The
    ``expert`` is also a config field (the expert spec), so it is looked for as an ``algo`` value only."""
    api.load_builtin()
    names = [n for n in api.REGISTRY if n != "expert"]
    for mod in (report, groups, plots, tables):
        src = Path(mod.__file__).read_text()
        said = [n for n in names if f'"{n}"' in src or f"'{n}'" in src]
        assert not said, f"{mod.__name__} names {said}"
        assert not re.search(r"""algo\)?\s*(==|in)\s*\(?["']expert""", src), mod.__name__


# -- the terminal summary (``bench`` without --full) -----------------------------------------------


def _two_settings(n_algos: int) -> list[dict[str, Any]]:
    algos = ("bc", "dagger")[:n_algos]
    return [mk(a, s, 100.0 + 10 * i + s, preset=p) for i, p in enumerate((None, "cartpole/hard")) for a in algos
            for s in range(2)]


@pytest.mark.parametrize("case, rows, notes, table", [
    ("settings x algorithms: the glance table", _two_settings(2), "", "## Regimes at a glance"),
    ("one algorithm: no glance table, the results table", _two_settings(1), "", "## Results per configuration"),
    ("bench's notes: first lines only", _two_settings(2),
     "\n\n**Partial report** (written with `--report-only`): cells not yet run or incomplete:\n\n- a cell: 0/2 seeds",
     "## Regimes at a glance"),
])
def test_the_summary_is_the_title_the_notes_and_one_table(case: str, rows: list[dict[str, Any]], notes: str,
                                                         table: str) -> None:
    md = report.markdown(rows, "Suite `s`", "the suite's prose" + notes)
    text = report.summary(md)
    assert text.startswith("# Suite `s`\n") and table in text, case
    assert table_rows(text, table) == table_rows(md, table)  # the report's own table, whole
    headings = [ln for ln in text.splitlines() if ln.startswith("## ")]
    assert len(headings) == 1 and "the suite's prose" not in text and "What was run" not in text
    if notes:
        assert "**Partial report** (written with `--report-only`): cells not yet run or incomplete: (listed in the full report)" in text
        assert "- a cell" not in text


def test_a_report_without_rows_is_its_own_summary() -> None:
    md = report.markdown([], "Suite `s`", "prose")
    assert report.summary(md) == md


def test_rows_trained_on_a_dataset_say_what_their_mismatch_is_measured_against() -> None:
    """The Minari user's surprise: a dataset's rows report mismatch against the shipped expert, a
    policy that did not make the data; the report says so, naming the dataset and its policy."""
    rows = [mk("bc", s, 480.0 + s, dataset="minari:me/cartpole-v0",
               info={"labels_from": "ppo-seed-3", "expert_id": "zoo:CartPole-v1"}) for s in range(3)]
    md = report.markdown(rows, "data")
    note = next(line for line in md.splitlines() if line.startswith("* **Trained on a dataset**"))
    assert "`minari:me/cartpole-v0` (made by ppo-seed-3)" in note and "zoo:CartPole-v1" in note
    assert "not necessarily the policy that made the data" in note
    assert not any("Trained on a dataset" in line for line in report.markdown(few_rows(), "few").splitlines())
