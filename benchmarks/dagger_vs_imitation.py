"""DAgger side by side with imitation 1.0.1's SimpleDAggerTrainer: CPU seconds to reach return 500 on CartPole-v1.

Each side runs in a fresh process, one seed at a time, single-threaded (one torch thread), with the
same expert (alice-il's shipped CartPole-v1 expert, loaded into an SB3 policy on imitation's side)
and the same stopping rule: after the start (BC on the first expert data) and after every round,
the learner's deterministic policy plays ``--eval-episodes`` episodes; the run stops when their mean
return reaches 500, or after ``--rounds`` rounds. The figure is the process's CPU time
(``time.process_time``) from after its imports to the stop, evaluations and demonstrations included.

* imitation: ``SimpleDAggerTrainer`` at its defaults (β = 1 in round 0, linear to 0 over 15 rounds;
  ≥ 3 episodes and ≥ 500 steps per round; BC 4 epochs on all data, batch 32), one ``train`` call per round.
* alice-il: ``alice_il.algorithms.dagger.train`` at the library defaults, from ``--demos`` expert
  trajectories (default 3, imitation's round 0) and ``--steps`` gradient steps per fit (default
  10000, the regimes protocol), with ``--params`` (JSON, e.g. '{"round_steps": 2000}'); its own loop,
  with the evaluation after each iterate.

imitation needs older pins than alice-il (gymnasium 0.29, stable-baselines3 2.2), so it runs in a
venv of its own, built once under ``--venv`` (default /tmp/alice-il-imitation-venv, never in the
repository) with ``PINS``. Where it cannot be built (no network), the script prints why and exits 0
with ``{"skipped": ...}`` as its JSON line.

    python benchmarks/dagger_vs_imitation.py [--seeds 3] [--rounds 20] [--params '{}'] [--venv DIR] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PINS = ["imitation==1.0.1", "torch==2.13.0", "stable-baselines3==2.2.1", "gymnasium==0.29.1", "numpy==2.4.6"]
TARGET = 500.0
ENV_ID = "CartPole-v1"
ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

IMITATION_CHILD = r'''
import json, sys, tempfile, time
import numpy as np, torch
torch.set_num_threads(1)
from imitation.algorithms import bc, dagger
from imitation.data.wrappers import RolloutInfoWrapper
from imitation.util import logger as imit_logger
from imitation.util.util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.policies import ActorCriticPolicy

seed, npz, rounds, episodes, target = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
t0 = time.process_time()
torch.manual_seed(seed)  # the BC learner's initial weights
rng = np.random.default_rng(seed)
venv = make_vec_env("CartPole-v1", rng=rng, n_envs=1, post_wrappers=[lambda env, _: RolloutInfoWrapper(env)])
eval_env = make_vec_env("CartPole-v1", rng=np.random.default_rng(seed + 1_000_003), n_envs=1)
expert = ActorCriticPolicy(venv.observation_space, venv.action_space, lambda _: 0.0,
                           net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh)
w = np.load(npz)
with torch.no_grad():
    for i, mod in enumerate((expert.mlp_extractor.policy_net[0], expert.mlp_extractor.policy_net[2], expert.action_net)):
        mod.weight.copy_(torch.from_numpy(w[f"w{i}"]))
        mod.bias.copy_(torch.from_numpy(w[f"b{i}"]))
log = imit_logger.configure(format_strs=[])
learner = bc.BC(observation_space=venv.observation_space, action_space=venv.action_space, rng=rng, custom_logger=log)
steps = [0]
step = learner.optimizer.step
def counted(*a, **k):
    steps[0] += 1
    return step(*a, **k)
learner.optimizer.step = counted
out = {"side": "imitation", "seed": seed, "rounds": 0, "returns": []}
with tempfile.TemporaryDirectory() as d:
    trainer = dagger.SimpleDAggerTrainer(venv=venv, scratch_dir=d, expert_policy=expert, bc_trainer=learner, rng=rng,
                                         custom_logger=log)
    for r in range(rounds + 1):
        trainer.train(1, bc_train_kwargs={"progress_bar": False})  # one round: roll out, aggregate, BC 4 epochs
        ret, _ = evaluate_policy(trainer.policy, eval_env, n_eval_episodes=episodes, deterministic=True)
        out["returns"].append(float(ret))
        out["rounds"] = r
        if ret >= target:
            break
out.update(cpu_s=time.process_time() - t0, gradient_steps=steps[0], env_steps=sum(len(t) for t in trainer._all_demos),
           reached=out["returns"][-1] >= target)
print(json.dumps(out))
'''


def alice_child(seed: int, rounds: int, episodes: int, demos: int, steps: int, params: dict[str, object]) -> dict[str, object]:
    """alice-il's DAgger to the stopping rule, in this (fresh) process."""
    import time

    import torch

    torch.set_num_threads(1)
    from alice_il.algorithms import dagger
    from alice_il.algorithms.api import TrainInputs
    from alice_il.algorithms.bc import BCConfig
    from alice_il.algorithms.dagger import DaggerConfig
    from alice_il.algorithms.fit import FitConfig
    from alice_il.data import collect_demos, rollout
    from alice_il.experts import load_expert
    from alice_il.policies import PolicyConfig

    t0 = time.process_time()
    expert = load_expert(None, ENV_ID)
    trajs = collect_demos(ENV_ID, expert, demos, seed=1_000_000 * (seed + 1))
    learner = BCConfig(policy=PolicyConfig(hidden=(64,)), fit=FitConfig(steps=steps, standardize="none"))
    cfg = DaggerConfig(**{"rounds": rounds, **params})  # type: ignore[arg-type]
    returns: list[float] = []

    class Reached(Exception):
        pass

    def check(policies: list) -> None:  # type: ignore[type-arg]
        returns.append(float(np.mean([t.ret for t in rollout(ENV_ID, policies[0], episodes, seed=7_000_000 + seed)])))
        if returns[-1] >= TARGET:
            raise Reached

    def until_target(start, refits, visit, refit, *, visit_last=True):  # type: ignore[no-untyped-def]
        iterates = [start]
        check(start)
        for i in range(refits):
            visit(i, iterates[i])
            iterates.append(refit(i, iterates[i]))
            check(iterates[-1])
        return iterates

    dagger.run_iterates = until_target  # the library's rounds, evaluated after each iterate
    task = TrainInputs.from_demos([trajs], ENV_ID, bc=learner, seeds=[seed], expert=expert)
    with contextlib.suppress(Reached):
        dagger.train(task, cfg)
    retrain = cfg.retrain_steps(steps, demos)
    return {"side": "alice-il", "seed": seed, "rounds": len(returns) - 1, "returns": returns,
            "cpu_s": time.process_time() - t0, "gradient_steps": steps + retrain * (len(returns) - 1),
            "env_steps": int(task.members[0].expert.queries) + sum(len(t) for t in trajs), "reached": returns[-1] >= TARGET}


def ensure_venv(venv: Path) -> tuple[Path | None, str]:
    """imitation's venv (built once with ``PINS``): its python, or None and why it could not be built."""
    py, stamp = venv / "bin" / "python", venv / "alice-il-pins.txt"
    if py.exists() and stamp.exists() and stamp.read_text().split() == PINS:
        return py, "cached"
    base = shutil.which("python3.11") or (sys.executable if sys.version_info[:2] == (3, 11) else None)
    if base is None:
        return None, "no python3.11 on PATH (imitation 1.0.1's pins need Python 3.11)"
    try:
        subprocess.run([base, "-m", "venv", "--clear", str(venv)], check=True, capture_output=True, text=True, timeout=300)
        p = subprocess.run([str(py), "-m", "pip", "install", "--quiet", *PINS], capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"cannot build the imitation venv at {venv}: {e}"
    if p.returncode != 0:
        lines = [x for x in p.stderr.strip().splitlines() if x.strip()] or ["pip failed"]
        return None, f"cannot install {' '.join(PINS)} into {venv} (offline?): {lines[-1]}"
    stamp.write_text("\n".join(PINS) + "\n")
    return py, "built"


def export_expert(where: Path) -> Path:
    """The shipped CartPole-v1 expert's layers as .npz (tanh MLP 4-64-64-2, argmax head) for the imitation side."""
    from safetensors.numpy import load_file

    from alice_il.experts.load import ZOO

    t = load_file(str(Path(ZOO) / ENV_ID / "weights.safetensors"))
    out = where / "cartpole-expert.npz"
    np.savez(out, **{f"{k}{i}": t[f"layers.{i}.{n}"] for i in range(3) for k, n in (("w", "weight"), ("b", "bias"))})
    return out


def run(cmd: list[str], extra_env: dict[str, str] | None = None) -> dict[str, object]:
    p = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **ENV, **(extra_env or {})})
    if p.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed (exit {p.returncode}): {p.stderr.strip()[-1500:]}")
    result: dict[str, object] = json.loads(p.stdout.strip().splitlines()[-1])
    return result


def summary(rows: list[dict[str, object]]) -> dict[str, object]:
    def mean(side: str, key: str) -> float:
        return float(np.mean([float(r[key]) for r in rows if r["side"] == side]))  # type: ignore[arg-type]

    out: dict[str, object] = {}
    for side in ("imitation", "alice-il"):
        out[side] = {k: round(mean(side, k), 2) for k in ("cpu_s", "gradient_steps", "env_steps", "rounds")}
        out[side]["reached"] = sum(bool(r["reached"]) for r in rows if r["side"] == side)  # type: ignore[index]
    out["alice_vs_imitation_cpu"] = round(mean("alice-il", "cpu_s") / mean("imitation", "cpu_s"), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=20, help="round budget after the start")
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--demos", type=int, default=3)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--params", default="{}", help="alice-il DaggerConfig fields as JSON")
    ap.add_argument("--venv", type=Path, default=Path(tempfile.gettempdir()) / "alice-il-imitation-venv")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    params = json.loads(a.params)
    if not isinstance(params, dict):
        raise SystemExit(f"--params must be a JSON object of DaggerConfig fields; got {a.params!r}; e.g. '{{\"round_steps\": 2000}}'")
    if a.child is not None:
        print(json.dumps(alice_child(a.child, a.rounds, a.eval_episodes, a.demos, a.steps, params)))
        return
    py, why = ensure_venv(a.venv)
    if py is None:
        print(f"dagger_vs_imitation: skipped: {why}", file=sys.stderr)
        print(json.dumps({"skipped": why}))
        return
    npz = export_expert(a.venv)
    child = a.venv / "imitation_child.py"
    child.write_text(IMITATION_CHILD)
    rows = []
    for s in range(a.seeds):
        rows.append(run([str(py), str(child), str(s), str(npz), str(a.rounds), str(a.eval_episodes), str(TARGET)]))
        rows.append(run([sys.executable, __file__, "--child", str(s), "--rounds", str(a.rounds), "--eval-episodes",
                         str(a.eval_episodes), "--demos", str(a.demos), "--steps", str(a.steps), "--params", a.params]))
    out = {"params": params, "demos": a.demos, "steps": a.steps, "seeds": a.seeds, **summary(rows), "runs": rows}
    if a.json:
        print(json.dumps(out))
        return
    print(f"CPU s to mean return {TARGET:.0f} over {a.eval_episodes} episodes on {ENV_ID}, {a.seeds} seeds (one process each)")
    print("side       seed  rounds  gradient steps  env steps  CPU s  reached")
    for r in rows:
        print(f"{r['side']:<10} {r['seed']:>4}  {r['rounds']:>6}  {r['gradient_steps']:>14}  {r['env_steps']:>9}  "
              f"{float(r['cpu_s']):5.1f}  {r['reached']}")  # type: ignore[arg-type]
    print(f"alice-il / imitation CPU: {out['alice_vs_imitation_cpu']}")


if __name__ == "__main__":
    main()
