"""ALICE's training CPU time as a ratio of BC's, where the coverage gate fires and where it stays open.

The regimes suite's budgets (25 demonstrations, 10k steps per fit, the preset's learner) on
``cartpole/hard`` (the gate fires for every seed: the returned policy is BC) and
``mountaincar/goldilocks`` (the gate stays open), 3 seeds batched, one process: each cell's
training is timed by ``time.process_time`` around the algorithm's train call (demonstrations and
evaluation excluded). ``alice_vs_bc`` counts everything ALICE fits; ``without_bc_refit_vs_bc``
leaves out its refit on all demonstrations where that refit is the library's BC (the gate, or an
α = 0 choice), a fit a cache of the bc cell's fits can supply. Also each fit's share by label.

    python benchmarks/alice_cost.py [--presets cartpole/hard,mountaincar/goldilocks] [--json]
    python benchmarks/alice_cost.py --params '{"iterations": 2}' --params '{"alpha_grid": [0, 1]}'

Each ``--params`` (a JSON object of ``alice`` params) adds a cheaper setting, timed in the same
process after the default, so the settings of a cost-against-results study share one BC baseline.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")
# the fits themselves are measured: with the cache of fits the timed bc cell (after its warm-up)
# and alice's refit on all demonstrations would be read, not trained
os.environ["ALICE_IL_FIT_CACHE"] = "0"

import argparse
import json
import resource
import tempfile
import time
from collections import defaultdict
from typing import Any

import torch

SEEDS = [0, 1, 2]
BUDGET = {"demos": 25, "steps": 10000, "eval_episodes": 5, "heldout": 0}


class _Timed:
    """An algorithm's ``Spec`` whose train call adds its CPU seconds to ``spent``."""

    def __init__(self, spec: Any, spent: list[float]) -> None:
        self._spec, self._spent = spec, spent

    def __getattr__(self, name: str) -> Any:
        return getattr(self._spec, name)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        t = time.process_time()
        try:
            return self._spec(*args, **kwargs)
        finally:
            self._spent.append(time.process_time() - t)


def _fit_timer(fits: dict[str, float]) -> None:
    """Time every ``fit_policies`` call of the ALICE modules by its label (``desc``), the unweighted
    refit on all demonstrations (the library's BC) under its own label."""
    from alice_il.algorithms.alice import cov, cov_result

    for module in (cov, cov_result):
        real = module.fit_policies

        def timed(*args: Any, _real: Any = real, **kwargs: Any) -> Any:
            t = time.process_time()
            out = _real(*args, **kwargs)
            label = kwargs.get("desc", "fit")
            if label.endswith("refit on all demonstrations") and kwargs.get("weights") is None:
                label += " (bc)"
            fits[label] += time.process_time() - t
            return out

        module.fit_policies = timed  # type: ignore[attr-defined]


def cell_cpu(preset: str, algo: str, fits: dict[str, float], params: dict[str, Any] | None = None) -> float:
    """CPU seconds of one cell's training (3 seeds batched), the algorithm at ``params``."""
    from alice_il.experiments import runner
    from alice_il.experiments.config import RunConfig, from_dict
    from alice_il.experiments.presets import apply_preset

    spent: list[float] = []
    real = runner.check_algorithm

    def timed_check(cfg: Any, sim_state: bool) -> Any:
        spec, acfg, needs = real(cfg, sim_state)
        return _Timed(spec, spent), acfg, needs

    runner.check_algorithm = timed_check  # type: ignore[assignment]
    try:
        fits.clear()
        cfg = from_dict(RunConfig, apply_preset({"preset": preset, "algo": algo, **BUDGET, **({"params": params} if params else {})}))
        rows = runner.run_cell(cfg, SEEDS, store=None, progress=False)
    finally:
        runner.check_algorithm = real  # type: ignore[assignment]
    if algo == "alice":
        fits["gated seeds"] = float(sum(bool(r.get("coverage_gate")) for r in rows))
    return sum(spent)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", default="cartpole/hard,mountaincar/goldilocks")
    ap.add_argument("--params", action="append", default=[], metavar="JSON",
                    help="a JSON object of alice params: one more setting to time (repeat for several)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    variants = [json.loads(p) for p in a.params]
    for v in variants:
        if not isinstance(v, dict):
            ap.error(f"--params: {v!r} is not a JSON object; pass e.g. '{{\"iterations\": 2}}'")
    torch.set_num_threads(1)
    os.environ.setdefault("ALICE_IL_DATA", tempfile.mkdtemp(prefix="alice-cost-"))
    fits: dict[str, float] = defaultdict(float)
    _fit_timer(fits)
    out: dict[str, Any] = {}
    for preset in a.presets.split(","):
        cell_cpu(preset, "bc", fits)  # a warm-up: the demonstrations and the expert's first load
        bc = cell_cpu(preset, "bc", fits)
        alice = cell_cpu(preset, "alice", fits)
        bc_refit = fits.get("alice-cov: refit on all demonstrations (bc)", 0.0)
        out[preset] = {"bc_cpu_s": round(bc, 2), "alice_cpu_s": round(alice, 2), "alice_vs_bc": round(alice / bc, 2),
                       "without_bc_refit_vs_bc": round((alice - bc_refit) / bc, 2),
                       "gated_seeds": int(fits.pop("gated seeds", 0)),
                       "fits_vs_bc": {k: round(v / bc, 2) for k, v in sorted(fits.items())}}
        for v in variants:
            cpu = cell_cpu(preset, "alice", fits, v)
            out[preset].setdefault("variants", []).append(
                {"params": v, "alice_cpu_s": round(cpu, 2), "alice_vs_bc": round(cpu / bc, 2),
                 "gated_seeds": int(fits.pop("gated seeds", 0))})
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    if a.json:
        print(json.dumps(out))
        return
    for preset in a.presets.split(","):
        r = out[preset]
        print(f"{preset}: alice {r['alice_vs_bc']:.2f}x BC ({r['alice_cpu_s']:.1f} s vs {r['bc_cpu_s']:.1f} s CPU), "
              f"{r['without_bc_refit_vs_bc']:.2f}x without its BC refit; {r['gated_seeds']} of {len(SEEDS)} seeds gated")
        for k, v in r["fits_vs_bc"].items():
            print(f"    {k}: {v:.2f}x BC")
        for v in r.get("variants", []):
            print(f"  alice {json.dumps(v['params'])}: {v['alice_vs_bc']:.2f}x BC ({v['alice_cpu_s']:.1f} s CPU)")
    print(f"peak RSS {out['peak_rss_mb']} MB")


if __name__ == "__main__":
    main()
