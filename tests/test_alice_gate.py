"""What ALICE-Cov's iterative schedule does not fit: refits that are the BC start again (α = 0 from
scratch) reuse it, and the runs of a seed the coverage gate closes retire after the BC start.
Each is checked against the full path (every run refitted every iterate), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from alice_il.algorithms.alice import alice_cov, cov
from alice_il.algorithms.alice.alice_cov import IterativeConfig
from alice_il.algorithms.alice.cov import CovLoss
from alice_il.algorithms.api import Member, TrainInputs
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.fit import FitConfig
from alice_il.data import rollout
from alice_il.envs import make, space_of
from alice_il.policies import PolicyConfig

SPACE = space_of(make("CartPole-v1"))
KW = {"max_episode_steps": 40}
SMALL = BCConfig(policy=PolicyConfig(hidden=(16,)), fit=FitConfig(steps=100, eval_every=50, batch_size=64), val_fraction=0.2)
GRID = dict(alpha_grid=(0.0, 0.5, 1.0), warm_start=False, iterations=2, episodes=3, bc=SMALL)
#: the row fields of a gated seed that describe its α > 0 candidates, which stop at the BC start
CANDIDATE_FIELDS = {"env_steps", "alpha_criteria", "alpha_returns", "alpha_iterates", "alpha_best_return",
                    "alpha_selected_is_best_return"}


def _demos(expert, seed, one_path=False):
    if one_path:  # the Hard construction: one start path repeated, the learner's states uncovered
        return [rollout("CartPole-v1", expert, 1, seed=7, env_kwargs=KW, record_states=True)[0]] * 5
    return rollout("CartPole-v1", expert, 5, seed=100 * (seed + 1), env_kwargs=KW, record_states=True)


def _train(demo_sets, seeds, cfg, monkeypatch, *, full=False):
    """alice-cov's result and the members of each of its fits (label, seeds); ``full``: the path
    that refits every run every iterate (no reuse, no retirement)."""
    fits: list[tuple[str, list[int]]] = []
    real = cov.fit_policies

    def counted(*args, **kwargs):
        fits.append((kwargs["desc"], list(args[4])))
        return real(*args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(cov, "fit_policies", counted)
        if full:
            m.setattr(CovLoss, "is_start", lambda self, r, W: False)
            m.setattr(CovLoss, "retire", lambda self, i: [])
        task = TrainInputs("CartPole-v1", KW, SPACE, tuple(Member(s, d) for s, d in zip(seeds, demo_sets)), cfg.bc,
                           sim_state=True)
        return alice_cov.train(task, cfg), fits


def _params(p):
    return [t.detach().clone() for t in p.model.parameters()] + [torch.from_numpy(p.mean), torch.from_numpy(p.std)]


def _same(p, q):
    return all(torch.equal(a, b) for a, b in zip(_params(p), _params(q)))


def test_alpha0_refits_are_the_bc_start_and_reusing_it_changes_nothing(pd_expert, monkeypatch):
    """warm_start = False, α = 0: each refit of the full path is the BC start bit for bit (weights
    and normaliser), so the schedule reuses the BC start instead: no α = 0 member in any refit,
    every row field and every evaluated policy as on the full path."""
    seeds = [0, 1]
    demos = [_demos(pd_expert, s) for s in seeds]
    cfg = IterativeConfig(**GRID)
    captured = []
    real = cov.fit_policies
    monkeypatch.setattr(cov, "fit_policies", lambda *a, **k: captured.append(real(*a, **k)) or captured[-1])
    full, full_fits = _train(demos, seeds, cfg, monkeypatch, full=True)
    monkeypatch.undo()
    start, refits = captured[0], captured[1:]
    assert len(refits) == 2 and all(len(f.policies) == 3 * len(seeds) for f in refits)
    for f in refits:
        for r in range(len(f.policies)):  # runs seed-major: (seed, α) for α in (0, 0.5, 1)
            assert _same(f.policies[r], start.policies[r // 3]) == (r % 3 == 0)
    new, fits = _train(demos, seeds, cfg, monkeypatch)
    assert [len(s) for _, s in fits] == [2, 4, 4] and [len(s) for _, s in full_fits] == [2, 6, 6]
    for a, b in zip(new.members, full.members):
        assert a.info == b.info
        assert _same(a.policy, b.policy)
        assert a.also_evaluate.keys() == b.also_evaluate.keys()
        assert all(_same(a.also_evaluate[k], b.also_evaluate[k]) for k in a.also_evaluate)
    assert new.history == [{**h, "time_s": n["time_s"]} for h, n in zip(full.history, new.history)]


@pytest.mark.parametrize("grid", [True, False])
def test_a_gated_seed_trains_no_refit_and_keeps_its_result(pd_expert, monkeypatch, grid):
    """Seed 0's demonstrations are one path (the gate closes it), seed 1's cover its states. After
    the BC start, seed 0's runs that would be refitted retire: no refit has a member of seed 0.
    Seed 1's row is the full path's field for field; seed 0 returns the same policy (the BC start)
    with the same selection, coverage and α = 0 record — only the fields of its α > 0 candidates,
    which now stop at the BC start, change (fewer roll-outs: fewer env steps). Without a grid
    (one α = 1 run), the gated seed keeps iterate 0 only."""
    seeds = [0, 1]
    demos = [_demos(pd_expert, 0, one_path=True), _demos(pd_expert, 1)]
    cfg = IterativeConfig(**GRID, min_coverage=0.5) if grid else IterativeConfig(iterations=2, episodes=3, bc=SMALL,
                                                                                 warm_start=False, min_coverage=0.5)
    full, _ = _train(demos, seeds, cfg, monkeypatch, full=True)
    new, fits = _train(demos, seeds, cfg, monkeypatch)
    assert [m.info["coverage_gate"] for m in new.members] == [True, False]
    assert all(0 not in s for desc, s in fits if "refit" in desc) and any(1 in s for desc, s in fits if "refit" in desc)
    (g_new, o_new), (g_full, o_full) = new.members, full.members
    assert o_new.info == o_full.info and _same(o_new.policy, o_full.policy)
    assert _same(g_new.policy, g_full.policy)
    changed = {k for k in g_full.info if g_new.info[k] != g_full.info[k]}
    assert g_new.info.keys() == g_full.info.keys()
    assert g_new.info["env_steps"] < g_full.info["env_steps"]
    if grid:
        assert changed <= CANDIDATE_FIELDS
        assert g_new.info["alpha_iterates"][1:] == [0, 0] and g_new.info["alpha_selected"] == 0.0
        assert _same(g_new.also_evaluate["alpha_0"], g_full.also_evaluate["alpha_0"])
        assert len([h for h in new.history if h["seed"] == 0]) == 3 + 2  # α > 0 at iterate 0 only, α = 0 at 0, 1, 2
    else:
        assert g_new.info["iterate_returns"] == g_full.info["iterate_returns"][:1]
        assert g_new.info["selected_iterate"] == g_full.info["selected_iterate"] == 0
        assert len([h for h in new.history if h["seed"] == 0]) == 1
    seed1 = [{k: v for k, v in h.items() if k != "time_s"} for h in new.history if h["seed"] == 1]
    assert seed1 == [{k: v for k, v in h.items() if k != "time_s"} for h in full.history if h["seed"] == 1]


def test_fits_of_a_seed_do_not_depend_on_the_retired_members(pd_expert, monkeypatch):
    """Retiring a member from a batched refit leaves the other members' weights bit for bit: the
    open seed of a mixed batch is the open seed run alone."""
    cfg = IterativeConfig(**GRID, min_coverage=0.5)
    mixed, _ = _train([_demos(pd_expert, 0, one_path=True), _demos(pd_expert, 1)], [0, 1], cfg, monkeypatch)
    alone, _ = _train([_demos(pd_expert, 1)], [1], cfg, monkeypatch)
    assert mixed.members[1].info == alone.members[0].info and _same(mixed.members[1].policy, alone.members[0].policy)
    assert np.isfinite(alone.members[0].info["coverage"])
