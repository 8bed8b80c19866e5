"""CLI start-up: seconds of ``alice-il --help`` and of each kind of refusal, against a 1.5 s target.

Each command runs as its own process (``python -m alice_il.cli``, a fresh data folder), best of
``--repeat`` runs, beside ``python -c pass`` (the interpreter alone) and ``python -c "import torch"``
measured in the same run, so a loaded machine shows in the baselines too. Prints, per command,
its seconds, ``ratio`` = seconds / 1.5 (≤ 1 meets the target) and ``over_pass`` = seconds minus
the interpreter's; each command must exit 2 (a refusal) or 0 (``--help``), else the script fails.

    python benchmarks/cli_startup.py [--repeat 3] [--src OTHER_CHECKOUT/src] [--json]

``--src`` times another checkout's package (e.g. before a change) with the same cases.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 1.5
CART = ["run", "--env", "CartPole-v1", "--algo", "bc"]

#: (name, argv, expected exit code): one of each kind of refusal the CLI makes.
CASES: list[tuple[str, list[str], int]] = [
    ("help", ["--help"], 0),
    ("run-help", ["run", "--help"], 0),
    ("usage-unknown-flag", ["run", "--bogus"], 2),
    ("bad-range", [*CART, "--demos", "0"], 2),
    ("bad-set-key", [*CART, "--set", "heldot=1"], 2),
    ("bad-value", [*CART, "--lr", "nan"], 2),
    ("unknown-preset", [*CART, "--preset", "nosuch/x"], 2),
    ("bad-env-var", [*CART], 2),  # with ALICE_IL_WORKERS=abc
    ("data-is-file", [*CART], 2),  # with ALICE_IL_DATA a file
    ("unknown-suite", ["bench", "nosuchsuite", "--quiet"], 2),
    ("bench-seeds-zero", ["bench", "quick", "--seeds", "0", "--quiet"], 2),
    ("bench-report-only-retry", ["bench", "quick", "--retry-failed", "--report-only"], 2),
    ("bad-env-id", ["run", "--env", "NoSuchEnv-v0", "--algo", "bc"], 2),
    ("bad-hide", [*CART, "--hide", "99"], 2),
    ("unknown-algo", ["run", "--env", "CartPole-v1", "--algo", "bcc"], 2),
    ("bad-param", ["run", "--env", "CartPole-v1", "--algo", "dagger", "--param", "rounds=-1"], 2),
    ("bad-param-gail", ["run", "--env", "CartPole-v1", "--algo", "gail", "--param", "nope=1"], 2),  # SB3-based
    ("bad-value-gail", ["run", "--env", "CartPole-v1", "--algo", "gail", "--param", "timesteps=-1"], 2),
    ("bad-param-alice", ["run", "--env", "CartPole-v1", "--algo", "alice", "--param", "iterations=-1"], 2),
    ("missing-expert", ["run", "--env", "Acrobot-v1", "--algo", "bc", "--expert", "/nonexistent/expert"], 2),
    ("demos-info-missing", ["demos", "info", "/nonexistent.npz"], 2),
]


def timed(argv: list[str], env: dict[str, str], repeat: int, code: int | None) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        p = subprocess.run(argv, env=env, capture_output=True, text=True)
        best = min(best, time.perf_counter() - t)
        if code is not None and p.returncode != code:
            raise SystemExit(f"{' '.join(argv[2:])}: exit {p.returncode}, expected {code}: {p.stderr.strip()[-300:]}")
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per command (the best is reported)")
    ap.add_argument("--src", default=str(Path(__file__).resolve().parents[1] / "src"),
                    help="the source folder whose alice_il is timed (default: this checkout's)")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    a = ap.parse_args()
    py = sys.executable
    src = a.src
    with tempfile.TemporaryDirectory() as tmp:
        base = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", ""),
                "ALICE_IL_DATA": str(Path(tmp) / "data")}
        for var in ("ALICE_IL_WORKERS", "ALICE_IL_THREADS", "RAY_ADDRESS"):
            base.pop(var, None)
        (Path(tmp) / "afile").write_text("x")
        special = {"bad-env-var": {"ALICE_IL_WORKERS": "abc"}, "data-is-file": {"ALICE_IL_DATA": str(Path(tmp) / "afile")}}
        out: dict[str, object] = {"target_s": TARGET_S}
        pass_s = timed([py, "-c", "pass"], base, a.repeat, 0)
        out["python_pass_s"] = round(pass_s, 3)
        out["import_torch_s"] = round(timed([py, "-c", "import torch"], base, a.repeat, 0), 3)
        worst = 0.0
        for name, argv, code in CASES:
            s = timed([py, "-m", "alice_il.cli", *argv], {**base, **special.get(name, {})}, a.repeat, code)
            worst = max(worst, s / TARGET_S)
            out[name] = {"s": round(s, 3), "ratio": round(s / TARGET_S, 2), "over_pass_s": round(s - pass_s, 3)}
            if not a.json:
                print(f"{name:26s} {s:6.2f} s  ratio {s / TARGET_S:5.2f}", file=sys.stderr)
        out["worst_ratio"] = round(worst, 2)
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
