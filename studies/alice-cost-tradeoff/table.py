"""alice's cheaper settings against its default: the trade-off table of the study alice-cost-tradeoff.

    python studies/alice-cost-tradeoff/table.py ROWS.jsonl [ROWS.jsonl ...] [--seed-start 0]

Reads rows exported by ``alice-il results --export`` (the study's own) and the shipped
``results/v0.1/regimes.jsonl`` (BC, the reference DAgger and the default ``alice`` of the same
cells and seeds), and prints per setting and preset the mean normalised score, its paired
difference from the default ``alice`` (mean over seeds, 95% CI) and, on the Goldilocks presets,
the gap closed between BC and the reference DAgger (95% paired CI). Prints nothing it did not read.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from alice_il import stats  # noqa: E402
from alice_il.experiments.store import read_export  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "results" / "v0.1" / "regimes.jsonl"


def _label(params: dict[str, Any]) -> str:
    return json.dumps(params, sort_keys=True) if params else "default"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rows", nargs="+", type=Path, help="the study's exported rows (JSON Lines)")
    ap.add_argument("--shipped", type=Path, default=SHIPPED, help="the default alice, BC and DAgger rows")
    ap.add_argument("--seed-start", type=int, default=0, help="first seed of the block (0: calibration, 1000: confirmation)")
    a = ap.parse_args()
    lo, hi = a.seed_start, a.seed_start + 10
    score: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)  # (setting, preset) -> seed -> score
    base: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)   # (bc | dagger | dagger-ref, preset) -> ...
    for path in [a.shipped, *a.rows]:
        for _, r, _ in read_export(path):  # each line's key and content hash checked
            if not lo <= r["seed"] < hi or r.get("demos") != 25:
                continue
            p, s, v = r["preset"], r["seed"], r["normalized_score"]
            if r["algo"] == "alice":
                score[(_label(r["params"]), p)][s] = v
            elif r["algo"] == "bc" and not r["params"]:
                base[("bc", p)][s] = v
            elif r["algo"] == "dagger":
                base[("dagger-ref" if r["params"].get("reference") else "dagger", p)][s] = v
    settings = sorted({k[0] for k in score}, key=lambda k: (k != "default", k))
    presets = sorted({k[1] for k in score if k[0] != "default"})
    if not presets:
        sys.exit(f"table.py: no row of a cheaper setting in the given files (seeds {lo}-{hi - 1})")
    print(f"seeds {lo}-{hi - 1}; normalised score (expert 1, random 0); diff: setting − default alice, paired over seeds")
    print("| setting | preset | n | score | diff vs default [95% CI] | gap closed [95% CI] |")
    print("|---|---|---|---|---|---|")
    for st in settings:
        for p in presets:
            x = score.get((st, p))
            if not x:
                continue
            d = stats.paired(x, score.get(("default", p), {})) if st != "default" else None
            ref = base.get(("dagger-ref", p)) or base.get(("dagger", p), {})
            g = stats.gap_closed(x, base.get(("bc", p), {}), ref) if "goldilocks" in p else None
            ds = f"{d['diff']:+.3f} [{d['lo']:+.3f}, {d['hi']:+.3f}]" if d else "—"
            gs = f"{g['value']:.2f} [{g['lo']:.2f}, {g['hi']:.2f}]" if g else "—"
            print(f"| {st} | {p} | {len(x)} | {stats.nanmean(list(x.values())):.3f} | {ds} | {gs} |")


if __name__ == "__main__":
    main()
