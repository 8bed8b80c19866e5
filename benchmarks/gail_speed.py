"""GAIL env steps per CPU second against SB3 PPO alone on the same env and budget.

Setting: CartPole-v1, the shipped expert, 25 demonstrations, one seed, 1 torch thread, GAIL at
its defaults (PPO with 8 envs × 256 steps per rollout, 10 epochs, batch 256, a (64, 64)
discriminator with 8 minibatch steps per rollout) for ``--timesteps`` env steps. The baseline is
SB3 PPO with the same settings and network on the env's own reward (``DummyVecEnv`` of
``Monitor``-wrapped envs, no view, no discriminator), in the same run: best of ``--rounds``
interleaved rounds of each, after a warm-up of each (imports). The ratio GAIL / PPO weighs
GAIL's own work (the discriminator, the reward relabelling, the view wrappers) against what its
vectorised env and training skip of the stock SB3 loop (per-step deep copies, distribution
argument checks); the CPU seconds of one regimes seed (100k env steps, rounded up to whole
rollouts) are extrapolated from GAIL's CPU per env step.

    python benchmarks/gail_speed.py [--timesteps 20480] [--rounds 2] [--json]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import math
import resource
import time

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from alice_il.algorithms import gail
from alice_il.algorithms.api import TrainInputs
from alice_il.algorithms.gail import GailConfig
from alice_il.data import collect_demos
from alice_il.envs import make
from alice_il.experts import load_expert

ENV = "CartPole-v1"
REGIMES_STEPS = 100_000


def gail_cpu(inputs: TrainInputs, cfg: GailConfig) -> tuple[float, int]:
    """(CPU seconds, env steps) of one GAIL seed."""
    t = time.process_time()
    res = gail.train(inputs, cfg)
    return time.process_time() - t, int(res.members[0].info["env_steps"])


def ppo_cpu(cfg: GailConfig, hidden: list[int]) -> tuple[float, int]:
    """(CPU seconds, env steps) of SB3 PPO alone with GAIL's PPO settings on the env's reward."""
    t = time.process_time()
    venv = DummyVecEnv([lambda: Monitor(make(ENV)) for _ in range(cfg.n_envs)])
    model = PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden}}, seed=0, device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=cfg.timesteps)
    venv.close()
    return time.process_time() - t, int(model.num_timesteps)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--timesteps", type=int, default=20_480)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(1)
    expert = load_expert(None, ENV)
    inputs = TrainInputs.from_demos([collect_demos(ENV, expert, 25, seed=1_000_000)], ENV, seeds=[0])
    hidden = list(inputs.bc.policy.resolved(inputs.space).hidden)
    cfg = GailConfig(timesteps=a.timesteps)
    tiny = GailConfig(timesteps=256, n_envs=2, n_steps=64, batch_size=64, n_epochs=1, disc_steps=1)
    gail_cpu(inputs, tiny), ppo_cpu(tiny, hidden)  # warm-up: imports and first calls
    runs: dict[str, list[tuple[float, int]]] = {"gail": [], "ppo": []}
    for _ in range(a.rounds):
        runs["gail"].append(gail_cpu(inputs, cfg))
        runs["ppo"].append(ppo_cpu(cfg, hidden))
    best = {k: min(v) for k, v in runs.items()}
    sps = {k: steps / cpu for k, (cpu, steps) in best.items()}
    rollout = cfg.n_envs * cfg.n_steps
    regimes_steps = math.ceil(REGIMES_STEPS / rollout) * rollout
    out = {"env": ENV, "timesteps": best["gail"][1], "rounds": a.rounds,
           "gail_cpu_s": round(best["gail"][0], 2), "ppo_cpu_s": round(best["ppo"][0], 2),
           "gail_env_steps_per_cpu_s": round(sps["gail"], 1), "ppo_env_steps_per_cpu_s": round(sps["ppo"], 1),
           "gail_vs_ppo": round(sps["gail"] / sps["ppo"], 3),
           "gail_cpu_s_per_regimes_seed": round(regimes_steps / sps["gail"], 1),
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
    if a.json:
        print(json.dumps(out))
        return
    print(f"GAIL on {ENV}, one seed, {out['timesteps']} env steps (best of {a.rounds} rounds, CPU time):")
    print(f"  GAIL      {out['gail_env_steps_per_cpu_s']:>8} env steps per CPU s ({out['gail_cpu_s']} s)")
    print(f"  PPO alone {out['ppo_env_steps_per_cpu_s']:>8} env steps per CPU s ({out['ppo_cpu_s']} s)")
    print(f"  GAIL / PPO {out['gail_vs_ppo']}; one regimes seed ({regimes_steps} env steps) ≈ "
          f"{out['gail_cpu_s_per_regimes_seed']} CPU s; peak RSS {out['peak_rss_mb']} MB")


if __name__ == "__main__":
    main()
