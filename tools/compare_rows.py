"""Run a list of small cells under two checkouts and compare their rows field by field.

    python tools/compare_rows.py OLD_SRC [NEW_SRC] [--cells smoke|alice|gail|all] [--only TEXT] [--drop KEY] [--out DIR]

A refactor that must not change results proves it with this: each side runs the same cells (seeds
0–2 batched, ``runner.run_cell``, no store) in its own process with ``PYTHONPATH`` set to its
``src`` folder and ``ALICE_IL_DATA`` set to a fresh folder, so neither shares a cache with the
other. ``smoke`` is every built-in algorithm at its smoke params on CartPole and a toy MDP;
``alice`` the ALICE family's code paths at small params, then its full defaults; ``all`` both;
``gail`` (not in ``all``) the algorithms that train member by member: GAIL at whole rollouts on
presets with every view and on a continuous env, AIRL, Reset-IRL, SQIL and IQ-Learn at smoke params.
Every row field is compared except the key, the code and row digests and the timing fields
(``runner.is_timing``); ``--drop KEY`` also leaves out a field (at any depth) that the change
removes on purpose. The side files are written after every cell under ``--out`` (a rerun
resumes). Prints one line per cell and a summary; exit code 1 on any difference.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SEEDS = [0, 1, 2]
IGNORED = {"key", "code_digest", "row_digest"}
CARTPOLE: dict[str, Any] = {"env": "CartPole-v1", "hide": [1], "noise": 0.3, "demos": 4, "steps": 300,
                            "eval_episodes": 4, "heldout": 2, "hidden": [16]}
TOY: dict[str, Any] = {"env": "alice_il/ToyKRecoverable-v0", "expert": "alice_il.envs.toys:expert", "hide": [2, 3, 4, 5],
                       "noise": 0.2, "max_steps": 30, "hidden": [8], "demos": 6, "steps": 200, "eval_episodes": 4,
                       "heldout": 2}
PENDULUM: dict[str, Any] = {"env": "Pendulum-v1", "demos": 4, "steps": 300, "eval_episodes": 3, "heldout": 1,
                            "hidden": [16], "max_steps": 60}
ITER = {"iterations": 1, "episodes": 3}
FAIL = {"iterations": 1, "episodes": 3, "steps": 20}
SMALL_FAIL = {"iterations": 2, "episodes": 5, "steps": 100}
SMALL_FORWARD = {"variant": "forward", "episodes": 5, "steps_per_t": 10}
ALICE = {**ITER, "forward_options": {"episodes": 3, "steps_per_t": 5, "horizon": 20}}

#: Every built-in algorithm at small params.
SMOKE: list[tuple[str, dict[str, Any]]] = [
    ("expert", {}), ("random", {}), ("bc", {}), ("bc-h", {}), ("dagger", {"rounds": 2, "episodes": 2}),
    ("dart", {"rounds": 2}), ("alice-cov", ITER), ("alice", ALICE), ("alice-fail", FAIL), ("alice-cov-fail", FAIL),
    ("gail", {"timesteps": 256, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2, "disc_steps": 2,
              "disc_batch": 32}),
]
CART60 = {**CARTPOLE, "max_steps": 60}


def _alice_cells() -> list[tuple[str, dict[str, Any]]]:
    """The ALICE family's code paths: the cheap ones first, then the full defaults."""
    presets = [(f"{preset} {algo} smoke", {"preset": preset, "algo": algo, "demos": 4, "steps": 200, "eval_episodes": 3,
                                           "heldout": 1, "max_steps": 60, "params": params})
               for preset in ("mountaincar/goldilocks", "cartpole/hard")
               for algo, params in (("alice-cov", ITER), ("alice", ALICE), ("alice-fail", FAIL), ("alice-cov-fail", FAIL))]
    small = [
        ("Pendulum alice-fail", {**PENDULUM, "algo": "alice-fail", "params": SMALL_FAIL}),
        ("Pendulum alice-cov-fail", {**PENDULUM, "algo": "alice-cov-fail", "params": SMALL_FAIL}),
        ("Pendulum alice-cov-fail forward", {**PENDULUM, "algo": "alice-cov-fail", "params": SMALL_FORWARD}),
        ("alice-cov forward small", {**CART60, "algo": "alice-cov", "params": {**SMALL_FORWARD, "steps_per_t": 20}}),
        ("alice-cov alpha_grid small", {**CART60, "algo": "alice-cov",
                                        "params": {"alpha_grid": [0.0, 0.5, 1.0], "iterations": 2, "episodes": 5}}),
        ("alice-fail small", {**CART60, "algo": "alice-fail", "params": SMALL_FAIL}),
        ("alice-fail forward small", {**CART60, "algo": "alice-fail", "params": SMALL_FORWARD}),
        ("alice-fail state-action small", {**CART60, "algo": "alice-fail",
                                           "params": {**SMALL_FAIL, "adversary": "state-action"}}),
        ("alice-cov-fail small", {**CART60, "algo": "alice-cov-fail", "params": SMALL_FAIL}),
        ("alice-cov-fail forward small", {**CART60, "algo": "alice-cov-fail", "params": SMALL_FORWARD}),
        ("alice forward candidate small", {**CART60, "algo": "alice", "params": {
            "iterations": 1, "episodes": 5, "min_coverage": 0.0, "forward_options": {"episodes": 5, "steps_per_t": 10}}}),
    ]
    defaults = [(f"{algo} default", {**CART60, "algo": algo}) for algo in ("alice-cov", "alice", "alice-fail", "alice-cov-fail")]
    defaults += [(f"{algo} forward", {**CART60, "algo": algo, "params": {"variant": "forward"}})
                 for algo in ("alice-cov", "alice-fail", "alice-cov-fail")]
    return presets + small + defaults


def _gail_cells() -> list[tuple[str, dict[str, Any]]]:
    """The algorithms that train member by member (SB3 under a view env): GAIL at a few whole
    rollouts on presets with each view (hidden indices, action history) and a continuous env, the
    others at their smoke params."""
    from alice_il.algorithms import api

    api.load_builtin()
    base = {"demos": 4, "steps": 200, "eval_episodes": 3, "heldout": 1, "max_steps": 200}
    presets = ("cartpole/hard", "mountaincar/goldilocks", "acrobot/goldilocks", "yellow-light/latching")
    out = [(f"{preset} gail", {"preset": preset, **base, "algo": "gail", "params": {"timesteps": 4096}})
           for preset in presets]
    out.append(("Pendulum-v1 gail", {**PENDULUM, "algo": "gail", "params": {"timesteps": 2048, "n_envs": 4}}))
    out += [(f"{preset} {algo}", {"preset": preset, **base, "algo": algo, "params": dict(api.REGISTRY[algo].smoke_params or {})})
            for preset in ("cartpole/hard", "acrobot/goldilocks") for algo in ("airl", "reset-irl", "sqil", "iq-learn")]
    return out


def cells(which: str) -> list[tuple[str, dict[str, Any]]]:
    smoke = [(f"{base['env']}/{algo}", {**base, "algo": algo, "params": params}) for base in (CARTPOLE, TOY)
             for algo, params in SMOKE]
    if which == "gail":
        return _gail_cells()
    return {"smoke": smoke, "alice": _alice_cells(), "all": smoke + _alice_cells()}[which]


def run_side(out: Path, which: str, only: str | None) -> None:
    """The cells' rows under the checkout on ``sys.path``, written to ``out`` after every cell."""
    from alice_il.experiments.config import RunConfig, from_dict
    from alice_il.experiments.presets import apply_preset
    from alice_il.experiments.runner import run_cell

    rows: dict[str, list[dict[str, Any]]] = json.loads(out.read_text()) if out.exists() else {}
    for label, d in cells(which):
        if label in rows or (only and only not in label):
            continue
        cfg = from_dict(RunConfig, apply_preset(dict(d)) if "preset" in d else dict(d))
        rows[label] = run_cell(cfg, SEEDS, progress=False)
        out.write_text(json.dumps(rows, default=str, sort_keys=True))
        print(f"  {label}", file=sys.stderr, flush=True)


def _strip(x: Any, drop: set[str]) -> Any:
    if isinstance(x, dict):
        return {k: _strip(v, drop) for k, v in x.items() if k not in drop}
    if isinstance(x, list):
        return [_strip(v, drop) for v in x]
    return x


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return bool(a == b)


def differences(old: dict[str, list[dict[str, Any]]], new: dict[str, list[dict[str, Any]]],
                drop: set[str]) -> dict[str, list[str]]:
    """Per cell both sides ran, ``seed S: field`` for every compared field in which the rows differ."""
    from alice_il.experiments.runner import is_timing

    out: dict[str, list[str]] = {}
    for name in sorted(set(old) & set(new)):
        a_rows, b_rows = _strip(old[name], drop), _strip(new[name], drop)
        if len(a_rows) != len(b_rows):
            out[name] = ["a different number of rows"]
            continue
        diff = []
        for a, b in zip(a_rows, b_rows):
            keys = {k for k in set(a) | set(b) if k not in IGNORED and not is_timing(k)}
            diff += [f"seed {a.get('seed')}: {k}" for k in sorted(keys) if k not in a or k not in b or not _same(a[k], b[k])]
        out[name] = diff
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path, nargs="?", help="the old checkout's src folder")
    ap.add_argument("new", type=Path, nargs="?", default=ROOT / "src", help="the new checkout's src folder")
    ap.add_argument("--cells", choices=("smoke", "alice", "gail", "all"), default="all")
    ap.add_argument("--only", help="run only the cells whose label contains this text")
    ap.add_argument("--drop", action="append", default=[], help="a row field or history key the change removes")
    ap.add_argument("--out", type=Path, help="where the side files go (a rerun resumes); default: a temporary folder")
    ap.add_argument("--side", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.side:
        run_side(args.side, args.cells, args.only)
        return 0
    if args.old is None:
        ap.error("give the old checkout's src folder")
    out = args.out or Path(tempfile.mkdtemp(prefix="compare-rows-"))
    out.mkdir(parents=True, exist_ok=True)
    sides = {}
    for side, src in (("old", args.old), ("new", args.new)):
        env = {**os.environ, "PYTHONPATH": str(src.resolve()), "ALICE_IL_DATA": str(out / f"data-{side}")}
        cmd = [sys.executable, __file__, "--side", str(out / f"{side}.json"), "--cells", args.cells]
        subprocess.run(cmd + (["--only", args.only] if args.only else []), env=env, check=True)
        sides[side] = json.loads((out / f"{side}.json").read_text())
    diff = differences(sides["old"], sides["new"], set(args.drop))
    for name, d in diff.items():
        print(f"{'DIFFERS' if d else 'same':7}  {name}: {len(sides['new'][name])} rows" + (f" ({', '.join(d[:8])})" if d else ""))
    n_bad = sum(bool(d) for d in diff.values())
    print(f"{len(diff)} cells × {len(SEEDS)} seeds compared, {n_bad} differ")
    return 1 if n_bad else 0


if __name__ == "__main__":
    sys.exit(main())
