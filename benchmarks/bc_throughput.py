"""BC gradient steps/s against bare PyTorch loops on the same data, in the same run.

Data: 25 CartPole-v1 expert trajectories (12,500 rows) from the shipped expert; learner MLP
(64,), Adam lr 1e-3, batch 256, 1 torch thread, best of 3 interleaved rounds, CPU seconds. Two
bare loops: the *exact* one computes as the library does — the padded per-member parameters of
an S = 1 ``EnsembleMLP`` (feature-major ``baddbmm``, re-strided gradients), the library's loss,
minibatches gathered from a feature-major copy of the rows and ``torch.optim.AdamW(fused=True)``
(the kernel ``FastAdamW`` calls) — the same kind of arithmetic, with none of
the fit's machinery; the *plain* one is ``nn.Sequential`` + ``torch.optim.Adam``, other
arithmetic (not batch-independent), for reference. Also: S = 7 seeds batched vs one seed.
Targets: BC ≥ 1.3× the exact bare loop; 7 seeds batched ≤ 2× the wall time of one.

    python benchmarks/bc_throughput.py [--steps 3000] [--json]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import resource
import time

import numpy as np
import torch
from torch.nn.functional import cross_entropy

from alice_il.algorithms import bc
from alice_il.algorithms.api import NoConfig, TrainInputs
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.fit import FitConfig
from alice_il.data import rollout
from alice_il.envs import make, space_of
from alice_il.experts import load_expert
from alice_il.policies import EnsembleMLP, PolicyConfig
from alice_il.types import flatten

clock = time.process_time


def exact_bare_loop(X: np.ndarray, Y: np.ndarray, steps: int, batch: int, hidden: int) -> float:
    model = EnsembleMLP([X.shape[1], hidden, 2], 1, "relu", seeds=[0])
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.0, fused=True)
    Xf, Yt = torch.from_numpy(np.ascontiguousarray(X.T[None])), torch.from_numpy(Y)  # (1, F, N) feature-major
    rng = np.random.default_rng(0)
    t = clock()
    for _ in range(steps):
        rows = torch.from_numpy(rng.integers(len(X), size=(1, batch)))
        out = model.forward_t(torch.gather(Xf, 2, rows[:, None, :].expand(1, Xf.shape[1], batch))).transpose(1, 2)
        loss = cross_entropy(out.reshape(-1, 2), Yt[rows].reshape(-1), reduction="none").reshape(1, batch).mean(1).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps / (clock() - t)


def bare_loop(X: np.ndarray, Y: np.ndarray, steps: int, batch: int, hidden: int) -> float:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, 2))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    Xt, Yt = torch.from_numpy(X), torch.from_numpy(Y)
    rng = np.random.default_rng(0)
    t = clock()
    for _ in range(steps):
        idx = torch.from_numpy(rng.integers(len(X), size=batch))
        loss = torch.nn.functional.cross_entropy(net(Xt[idx]), Yt[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps / (clock() - t)


def ours(demos: list, space, steps: int, seeds: list[int], batch: int, hidden: int) -> float:
    cfg = BCConfig(policy=PolicyConfig(hidden=(hidden,)), fit=FitConfig(steps=steps, batch_size=batch, eval_every=1000), val_fraction=0.0)
    inputs = TrainInputs.from_demos([demos] * len(seeds), "CartPole-v1", bc=cfg, seeds=seeds)
    t = clock()
    bc.train(inputs, NoConfig())
    return steps / (clock() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(1)
    env_id = "CartPole-v1"
    space = space_of(make(env_id))
    demos = rollout(env_id, load_expert(None, env_id), 25, seed=0)
    tx = flatten(demos)
    X, Y = tx.obs.astype(np.float32), tx.labels
    bare_loop(X, Y, 200, a.batch, a.hidden)  # warm-up
    # interleaved rounds, best of each: the machine is shared, so single timings are noisy
    exact_bare_loop(X, Y, 200, a.batch, a.hidden)
    bare = exact = one = seven = 0.0
    for _ in range(a.rounds):
        bare = max(bare, bare_loop(X, Y, a.steps, a.batch, a.hidden))
        exact = max(exact, exact_bare_loop(X, Y, a.steps, a.batch, a.hidden))
        one = max(one, ours(demos, space, a.steps, [0], a.batch, a.hidden))
        seven = max(seven, ours(demos, space, a.steps, list(range(7)), a.batch, a.hidden))
    res = {
        "rows": len(X),
        "bare_steps_per_s": round(bare, 1),
        "exact_bare_steps_per_s": round(exact, 1),
        "bc_steps_per_s": round(one, 1),
        "bc_vs_exact_bare": round(one / exact, 3),
        "bc_vs_bare": round(one / bare, 3),
        "bc7_steps_per_s": round(seven, 1),
        "seven_seeds_wall_vs_one": round(one / seven, 3),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
    if a.json:
        print(json.dumps(res))
        return
    print(f"data: {res['rows']} rows, MLP ({a.hidden},), batch {a.batch}, {a.steps} steps, 1 thread")
    print(f"plain bare PyTorch loop {res['bare_steps_per_s']:8.1f} steps/s   (other arithmetic, for reference)")
    print(f"exact bare PyTorch loop {res['exact_bare_steps_per_s']:8.1f} steps/s   (the library's arithmetic)")
    print(f"alice-il BC (1 seed)    {res['bc_steps_per_s']:8.1f} steps/s   ratio {res['bc_vs_exact_bare']:.2f}x the exact loop "
          f"(target >= 1.3x), {res['bc_vs_bare']:.2f}x the plain one")
    print(f"alice-il BC (7 seeds)   {res['bc7_steps_per_s']:8.1f} steps/s   wall 7 seeds / 1 seed = {res['seven_seeds_wall_vs_one']:.2f} (target <= 2.0)")
    print(f"peak RSS                {res['peak_rss_mb']:8.1f} MB")


if __name__ == "__main__":
    main()
