"""The zero-query algorithms at their defaults on Reacher-v5, the `easy-mujoco` protocol (no store).

    python studies/zq-reacher/run.py iq-learn -- 0 1
    python studies/zq-reacher/run.py reset-irl timesteps=300000 -- 0
    python studies/zq-reacher/run.py airl reward='"f"' log_std_init=-2 timesteps=200000 -- 0 --history

`easy-mujoco`'s Reacher-v5 cell (its shipped PPO expert, 25 demonstrations, ReLU MLP (512, 512),
Adam lr 1e-3, batch 256) with ``algo`` replaced, 20 evaluation episodes. Prints one JSON line per
seed: return, the expert's and random's, normalised score, env steps, wall time, code digest;
with ``--history``, then every eighth row of the algorithm's training history (and its last).
"""

from __future__ import annotations

import os

# One BLAS thread, as alice-il's CLI and workers run (set before NumPy loads): OpenBLAS's thread
# count changes a continuous expert's actions in the last bits, and a MuJoCo roll-out with them.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from alice_il.experiments.runner import run_cell  # noqa: E402
from alice_il.experiments.suites import load_suite  # noqa: E402
from alice_il.utils import set_torch_threads  # noqa: E402


def main(algo: str, params: dict[str, object], seeds: list[int], history: bool = False) -> None:
    set_torch_threads()  # one torch thread, as in bench's workers
    cells = [c for c in load_suite("easy-mujoco").cells if c.algo == "bc" and c.env == "Reacher-v5"]
    assert len(cells) == 1, cells
    cfg = dataclasses.replace(cells[0], algo=algo, params=params, eval_episodes=20)
    for s in seeds:
        logs = Path(tempfile.mkdtemp()) if history else None
        row = run_cell(cfg, [s], store=None, progress=False, log_root=logs)[0]
        print(json.dumps({"algo": algo, "params": params, "seed": s, "return": row["return_mean"], "expert": row["expert_return_mean"],
                          "random": row["random_return_mean"], "score": row["normalized_score"],
                          "env_steps": row.get("env_steps"), "expert_queries": row["expert_queries"],
                          "wall_s": round(row["wall_s"], 1), "code_digest": row["code_digest"]}), flush=True)
        for csv in sorted(logs.glob("*/metrics.csv")) if logs else []:
            head, *rows = csv.read_text().splitlines()
            shown = rows[::8] + ([rows[-1]] if (len(rows) - 1) % 8 else [])
            print("\n".join([head, *shown]), flush=True)


if __name__ == "__main__":
    i = sys.argv.index("--")
    kv = [a.split("=", 1) for a in sys.argv[2:i]]
    rest = sys.argv[i + 1:]
    main(sys.argv[1], {k: json.loads(v) for k, v in kv}, [int(a) for a in rest if a != "--history"], "--history" in rest)
