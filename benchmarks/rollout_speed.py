"""Roll-out + batched policy inference steps/s against raw ``env.step`` with random actions.

Same run, same process, 1 torch thread, best of 3 interleaved rounds, timed in process CPU
seconds (``time.process_time``: everything here is single-threaded, and on a shared machine CPU
time moves far less with the load than wall time does; ``--clock wall`` for wall time). Raw stepping runs on the
env ``alice_il.envs.make`` returns: Gymnasium's full wrapper stack (``TimeLimit``,
``OrderEnforcing``, ``PassiveEnvChecker``), the object a user gets from ``gymnasium.make``.
Every classic env is measured: CartPole-v1, Acrobot-v1, MountainCar-v0, Pendulum-v1 with their
shipped experts, and alice_il/YellowLight-v0 with its scripted expert; Hopper-v5 with a learner
MLP (512, 512) (the paper's MuJoCo learner, compute-bound: no target). The policy acts through
``alice_il.data.rollout`` (32 synchronous envs, one batched call per step); expert labelling is
measured too (``labeler=`` a second policy of the same size, the on-policy mismatch path), and
a roll-out of uniformly random actions (``RandomPolicy``: the raw loop's actions, next to no
policy cost), which isolates the roll-out's own overhead from the policy's forward pass.
Targets on the classic envs: ≥ 0.85× raw stepping, ≥ 0.8× with labelling.

    python benchmarks/rollout_speed.py [--steps 20000] [--envs CartPole-v1,...] [--json]
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import resource
import time
from typing import Any

import numpy as np
import torch

from alice_il.data import RandomPolicy, rollout
from alice_il.envs import make, space_of
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig, feature_dim, out_dim

#: env id -> the policy that acts (``None``: the shipped expert; a string: a scripted expert;
#: a tuple: a fresh learner MLP of those hidden sizes) and whether the ratio has a target.
ENVS: dict[str, tuple[Any, bool]] = {
    "CartPole-v1": (None, True),
    "Acrobot-v1": (None, True),
    "MountainCar-v0": (None, True),
    "Pendulum-v1": (None, True),
    "alice_il/YellowLight-v0": ("alice_il.envs.yellow_light:expert", True),
    "Hopper-v5": ((512, 512), False),
}
TARGET, TARGET_LABELLED = 0.85, 0.8
clock = time.process_time


def raw_steps_per_s(env_id: str, steps: int) -> float:
    env = make(env_id)
    space = space_of(env)
    rng = np.random.default_rng(0)
    acts = space.random_actions(rng, steps)
    env.reset(seed=0)
    t = clock()
    for a in acts:
        _, _, term, trunc, _ = env.step(a.item() if space.discrete else a)
        if term or trunc:
            env.reset()
    return steps / (clock() - t)


def learner(env_id: str, hidden: tuple[int, ...]) -> LearnerPolicy:
    space = space_of(make(env_id))
    cfg = PolicyConfig(hidden=hidden).resolved(space)
    f = feature_dim(cfg, space)
    model = EnsembleMLP([f, *hidden, out_dim(cfg, space)], 1)
    return LearnerPolicy(cfg, space, np.zeros(f, np.float32), np.ones(f, np.float32), model)


def acting_policy(env_id: str, spec: Any) -> Any:
    if isinstance(spec, tuple):
        return learner(env_id, spec)
    from alice_il.experts import load_expert

    return load_expert(spec, env_id)


class AsLabeler:
    """Labels with a second copy of a policy (stands in for an expert of the same size)."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy

    def label(self, obs: np.ndarray) -> np.ndarray:
        return self.policy.act(obs, np.zeros((len(obs), 0)), None)


def rollout_steps_per_s(env_id: str, policy: Any, steps: int, labeler: object = None) -> float:
    t = clock()
    n = 0
    i = 0
    while n < steps:
        trajs = rollout(env_id, policy, 32, seed=i, labeler=labeler)
        n += sum(len(tr) for tr in trajs)
        i += 32
    return n / (clock() - t)


def measure(env_id: str, spec: Any, steps: int, rounds: int) -> dict[str, Any]:
    pol = acting_policy(env_id, spec)
    rand = RandomPolicy(space_of(make(env_id)), seed=0)
    raw = ours = lab = machinery = 0.0
    for _ in range(rounds):
        raw = max(raw, raw_steps_per_s(env_id, steps))
        machinery = max(machinery, rollout_steps_per_s(env_id, rand, steps))
        ours = max(ours, rollout_steps_per_s(env_id, pol, steps))
        lab = max(lab, rollout_steps_per_s(env_id, pol, steps, labeler=AsLabeler(pol)))
    return {"raw_steps_per_s": round(raw), "rollout_steps_per_s": round(ours), "ratio": round(ours / raw, 3),
            "labelled_steps_per_s": round(lab), "labelled_ratio": round(lab / raw, 3),
            "random_policy_steps_per_s": round(machinery), "random_policy_ratio": round(machinery / raw, 3)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--envs", default=",".join(ENVS), help="comma-separated env ids (default: all of %(default)s)")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    global clock
    clock = time.process_time if a.clock == "cpu" else time.perf_counter
    env_ids = [e for e in a.envs.split(",") if e]
    unknown = [e for e in env_ids if e not in ENVS]
    if unknown:
        ap.error(f"--envs: unknown env id {unknown[0]!r}; use a comma-separated subset of {','.join(ENVS)}")
    torch.set_num_threads(1)
    res: dict[str, Any] = {e: measure(e, ENVS[e][0], a.steps, a.rounds) for e in env_ids}
    res["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    if a.json:
        print(json.dumps(res))
        return
    for env_id in env_ids:
        r, tgt = res[env_id], ENVS[env_id][1]
        t1 = f", target >= {TARGET}x" if tgt else ""
        t2 = f", target >= {TARGET_LABELLED}x" if tgt else ""
        print(f"{env_id:24s} raw env.step {r['raw_steps_per_s']:7d}/s   rollout+policy {r['rollout_steps_per_s']:7d}/s "
              f"({r['ratio']:.2f}x{t1})   + expert labels {r['labelled_steps_per_s']:7d}/s ({r['labelled_ratio']:.2f}x{t2})"
              f"   random policy {r['random_policy_steps_per_s']:7d}/s ({r['random_policy_ratio']:.2f}x)")
    print(f"peak RSS {res['peak_rss_mb']} MB")


if __name__ == "__main__":
    main()
