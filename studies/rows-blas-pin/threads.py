"""The `hopper/goldilocks` expert's mean return over the reference episodes, in this process's
BLAS threads. Run it in a fresh process each time (OpenBLAS reads the thread count when it loads):

    OPENBLAS_NUM_THREADS=1 python studies/rows-blas-pin/threads.py 50
    python studies/rows-blas-pin/threads.py 50
"""

import json
import os
import sys

import alice_il  # noqa: F401  (before NumPy: it pins the BLAS kernel)
from alice_il.envs import make, space_of
from alice_il.experiments.runner import REFERENCE_SEED, env_kwargs_of, evaluate
from alice_il.experiments.suites import load_suite
from alice_il.experts import load_expert


def main(episodes: int) -> None:
    cfg = next(c for c in load_suite("regimes-mujoco").cells if c.algo == "expert" and c.preset == "hopper/goldilocks")
    kw = env_kwargs_of(cfg)
    space = space_of(make(cfg.env, **kw))
    e = evaluate(load_expert(cfg.expert, cfg.env), cfg.env, n_episodes=episodes, seed=REFERENCE_SEED, space=space,
                 env_kwargs=kw)
    print(json.dumps({"OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"), "episodes": episodes,
                      "expert_return": e.return_mean}))


if __name__ == "__main__":
    main(int(sys.argv[1]))
