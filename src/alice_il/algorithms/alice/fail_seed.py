"""What the FAIL losses (ALICE-FAIL, ALICE-Cov-FAIL) share around their objectives: each seed's
working state and the per-seed feature map (``setup``), the forward schedule's lock-step roll-ins
(``RollIns``), the BC start, the iterate selection and ``run_fail`` (the start, then a schedule).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.algorithms.alice.fail_fit import member_features
from alice_il.algorithms.alice.fail_loss import next_inputs
from alice_il.algorithms.alice.iterative import Run
from alice_il.algorithms.alice.mmd import FeatureMap, make_feature_map
from alice_il.algorithms.alice.nextstate import Next, OneStep, require_states
from alice_il.algorithms.api import TrainInputs, TrainResult
from alice_il.algorithms.bc import train_bc
from alice_il.algorithms.fit import learners
from alice_il.algorithms.iterates import select_iterate
from alice_il.envs import Space, get_state
from alice_il.policies import EnsembleMLP, LearnerPolicy, PolicyConfig, decode
from alice_il.policies.heads import LOG_STD_RANGE, greedy
from alice_il.policies.nonstationary import TimeIndexedPolicy
from alice_il.types import Trajectory, flatten

if TYPE_CHECKING:
    from alice_il.algorithms.alice.alice_fail import FailSettings

#: Resamples of an iterate's roll-out episodes behind the guarded selection's test.
BOOTSTRAP = 1000

#: ``mmd-guarded``: the share of bootstrap resamples in which an iterate must beat the start.
GUARD_LEVEL = 0.95


@dataclass
class SeedState:
    """One seed's working state in a FAIL loss: its place in the batch, BC start, one-step simulator,
    minibatch stream, the expert's next states, the data it aggregated and what each iterate gave."""

    index: int  # its place in the batch (the feature map and the ensemble are batched)
    seed: int
    start: LearnerPolicy  # the BC start (its normalisation is kept by every refit)
    sim: OneStep  # its own one-step simulator (own next-state cache and step counts)
    rng: np.random.Generator  # minibatches, BC-term rows and sampled actions
    expert_z: np.ndarray  # kernel inputs of the expert's next states (n, dz)
    expert_t: np.ndarray  # the time step of each (n,)
    data: dict[str, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))
    """Aggregated data D, by name (one block per iteration)."""
    onp: list[float] = field(default_factory=list)  # per iterate: on-policy MMD² of its roll-outs
    boot: list[np.ndarray] = field(default_factory=list)  # per iterate: that MMD² on resampled episodes
    div: list[float] = field(default_factory=list)  # per refit: the divergence estimate it reached

    def aggregate(self, **blocks: np.ndarray) -> None:
        for key, block in blocks.items():
            self.data[key].append(block)

    def aggregated(self, key: str) -> np.ndarray:
        return np.concatenate(self.data[key])


def setup(demo_sets: Sequence[list[Trajectory]], env_id: str, space: Space, cfg: FailSettings, seeds: Sequence[int],
          start: Sequence[LearnerPolicy], env_kwargs: dict[str, Any] | None,
          stream: int) -> tuple[int, FeatureMap, list[SeedState]]:
    """What every FAIL loss computes first: the horizon, the per-seed feature map fitted on the
    expert's next states, and the seeds' states (``stream``: which "fail-minibatch" stream they draw from)."""
    horizon = max(len(tr) for trajs in demo_sets for tr in trajs)
    ez = [next_inputs(trajs) for trajs in demo_sets]
    fmap = make_feature_map([z for z, _ in ez], seeds, kind="rff", n_features=cfg.n_features,
                            bandwidth=cfg.bandwidth, standardize=True)
    members = [SeedState(m, s, p, OneStep(env_id, dict(env_kwargs or {}), cache=space.discrete),
                      streams.rng(s, "fail-minibatch", stream), z, t)
               for m, (s, p, (z, t)) in enumerate(zip(seeds, start, ez))]
    return horizon, fmap, members


def close(members: Sequence[SeedState]) -> None:
    for mem in members:
        mem.sim.close()


@dataclass
class RollIns:
    """One member's forward roll-in episodes (advanced in lock-step through its one-step simulator)
    and the per-step policies fitted so far."""

    member: SeedState
    states: np.ndarray  # (E, ds) simulator states
    obs: np.ndarray  # (E, *O)
    prev: np.ndarray  # (E, k, *A) previous actions, newest first
    alive: np.ndarray  # (E,) not terminated yet
    snaps: list[dict[str, torch.Tensor]] = field(default_factory=list)  # π_0 … π_t
    div: list[float] = field(default_factory=list)  # per step: the fit's divergence estimate

    @classmethod
    def reset(cls, mem: SeedState, episodes: int, history: int, space: Space) -> RollIns:
        ss, oo = [], []
        for e in range(episodes):
            o, _ = mem.sim.env.reset(seed=streams.reset_seed(mem.seed, "fail-rollin") + e)
            ss.append(get_state(mem.sim.env))
            oo.append(np.asarray(o, dtype=np.float32))
        prev = np.zeros((episodes, history, *space.act_shape), dtype=np.int64 if space.discrete else np.float32)
        return cls(mem, np.stack(ss), np.stack(oo), prev, np.ones(episodes, dtype=bool))

    def advance(self, out: torch.Tensor, nx: Next | None, live: np.ndarray, pcfg: PolicyConfig, space: Space) -> None:
        """Step the ``live`` roll-ins by π_t's greedy (or mean) action, from π_t's outputs ``out``
        (through their enumerated next states ``nx`` if given, else one simulator step each)."""
        a = greedy(out, pcfg, space)
        if nx is not None:
            assert space.discrete
            pick = np.arange(len(live))
            new_s, new_o, term = nx.states[pick, a], nx.obs[pick, a], nx.terminated[pick, a]
            a_exec = a
        else:
            a_exec = a if space.discrete else np.clip(a, space.low, space.high).astype(np.float32)
            nx = self.member.sim.step(self.states[live], a_exec[:, None])
            new_s, new_o, term = nx.states[:, 0], nx.obs[:, 0], nx.terminated[:, 0]
        self.states[live], self.obs[live] = new_s, new_o
        if pcfg.history:
            self.prev[live] = np.concatenate([a_exec.reshape(len(live), 1, *space.act_shape), self.prev[live, :-1]], axis=1)
        self.alive[live] &= ~term

    def policy(self, pcfg: PolicyConfig, space: Space, fmap: FeatureMap, algo: str,
               **extra: Any) -> tuple[TimeIndexedPolicy, dict[str, Any]]:
        """π_0 … π_{T−1} as one time-indexed policy (the BC start if no step was fitted), and its row
        info (with ``extra`` fields)."""
        mem, T = self.member, len(self.snaps)
        model = EnsembleMLP.from_members(self.snaps or [mem.start.model.member_state(0)], mem.start.model.sizes,
                                         pcfg.activation)
        reps = max(T, 1)
        pol = TimeIndexedPolicy(pcfg, space, np.repeat(mem.start.mean[None], reps, 0), np.repeat(mem.start.std[None], reps, 0),
                                model)
        dv = np.array(self.div) if self.div else np.zeros(0)
        info = {"expert_queries": 0, "variant": "forward", "horizon_trained": T, "loss": float(dv.mean()) if len(dv) else None,
                "rollins_alive_at_end": int(self.alive.sum()), "sim_steps": mem.sim.steps, "sim_cache_hits": mem.sim.hits,
                "bandwidth": float(fmap.bandwidth[mem.index]), **extra}
        pol.info.update({"algo": algo, "seed": mem.seed, **info})
        return pol, info


def bc_start(task: TrainInputs, cfg: FailSettings, algo: str) -> tuple[list[LearnerPolicy], list[LearnerPolicy] | None]:
    """Checks, and the BC start. FAIL needs π(a|s): for continuous actions the start is the library's
    BC (MSE head) given a Gaussian head with its mean (``gaussian_head``; the BC policies are
    returned too, else None); for discrete actions the library's BC itself."""
    cfg.check()
    demo_sets, space, seeds, progress = task.demos, task.space, task.seeds, task.progress
    for trajs in demo_sets:
        require_states(trajs, algo)
    pcfg = cfg.bc.policy.resolved(space)
    if space.discrete != (pcfg.head == "categorical") or (not space.discrete and pcfg.head != "gaussian"):
        raise ValueError(f"{algo} needs a stochastic policy: head must be 'gaussian' for continuous actions "
                         f"(got {pcfg.head!r}); the runner sets it when head is 'auto'")
    if space.discrete:
        return learners(train_bc(demo_sets, space, cfg.bc, seeds, progress=progress)), None
    det = replace(cfg.bc, policy=replace(cfg.bc.policy, head="deterministic"))
    bc = learners(train_bc(demo_sets, space, det, seeds, progress=progress))
    return [gaussian_head(p, trajs, pcfg) for p, trajs in zip(bc, demo_sets)], bc


def kept_as_bc(res: TrainResult, bc: Sequence[LearnerPolicy]) -> None:
    """Continuous actions: a seed whose selection kept the start (iterate 0) returns the library's BC
    policy itself — its Gaussian copy acts the same only to float rounding, which a chaotic task's
    returns can amplify — so such a row is BC's bit for bit; the start is evaluated as BC too."""
    for m, tm in enumerate(res.members):
        if tm.info.get("selected_iterate") == 0:
            assert isinstance(tm.policy, LearnerPolicy)
            bc[m].info.update(tm.policy.info)
            tm.policy = bc[m]
        tm.also_evaluate["init"] = bc[m]


def gaussian_head(p: LearnerPolicy, trajs: list[Trajectory], pcfg: PolicyConfig) -> LearnerPolicy:
    """A deterministic (MSE) policy ``p`` as a Gaussian one (``pcfg``, head "gaussian") with the same
    mean: the log-std outputs are a constant per action dimension (zero weights), the log of the
    root-mean-square residual of ``p``'s action on its demonstrations ``trajs`` in half-ranges of the
    action bounds, clamped to the head's log-std range. It acts (its mean) as ``p`` does, to float
    rounding (the wider last layer can change the matmul's blocking by an ulp)."""
    assert p.cfg.head == "deterministic" and p.space.low is not None and p.space.high is not None
    tx = flatten(trajs, history=pcfg.history)
    x = torch.from_numpy(member_features(tx.obs, tx.prev_acts, pcfg, p.space, p))
    with torch.no_grad():
        mean, _ = decode(p.model.member_forward(0, x), p.cfg, p.space)
    scale = (p.space.high - p.space.low) / 2
    rms = np.sqrt(np.mean((mean.numpy() - np.asarray(tx.labels)) ** 2, axis=0)) / scale
    log_std = np.clip(np.log(np.maximum(rms, 1e-12)), *LOG_STD_RANGE)
    state = p.model.member_state(0)
    last = len(p.model.sizes) - 2
    w, b = state[f"w{last}"], state[f"b{last}"]
    state[f"w{last}"] = torch.cat([w, torch.zeros_like(w)], dim=1)
    state[f"b{last}"] = torch.cat([b, torch.as_tensor(log_std, dtype=b.dtype).view(1, -1, 1)], dim=1)
    sizes = [*p.model.sizes[:-1], 2 * p.model.sizes[-1]]
    model = EnsembleMLP.from_members([state], sizes, pcfg.activation)
    return LearnerPolicy(pcfg, p.space, p.mean, p.std, model, dict(p.info))


def select(algo: str, cfg: FailSettings, iterates: list[list[LearnerPolicy]], members: Sequence[SeedState], runs: Sequence[Run],
           fmap: FeatureMap, extra: Sequence[dict[str, Any]]) -> tuple[list[LearnerPolicy], list[dict[str, Any]]]:
    """Per member, the iterate chosen by the selection rule (``FailSettings.selection``), with the
    logged evidence of every iterate (``iterate_p_below_start``: the share of bootstrap resamples
    whose MMD² is below the start's, the guarded rule's test)."""
    rule = cfg.selection_rule(members[0].start.space)
    out, infos = [], []
    for mem, run, ext in zip(members, runs, extra):
        p_below = [float(np.mean(b < mem.boot[0])) for b in mem.boot]
        c = choose_iterate(mem.onp, p_below, rule, GUARD_LEVEL)
        info = {
            "expert_queries": 0, "variant": "iterative", "selection": rule, "selected_iterate": c,
            "mmd2": float(mem.onp[c]), "iterate_mmd2": [float(x) for x in mem.onp],
            "iterate_p_below_start": p_below, "iterate_returns": [float(x) for x in run.returns],
            "loss": float(mem.div[-1]) if cfg.iterations else None,
            "iterate_loss": [float(x) for x in mem.div], "env_steps": int(run.env_steps),
            "sim_steps": mem.sim.steps, "bandwidth": float(fmap.bandwidth[mem.index]), **ext,
        }
        p = iterates[c][mem.index]
        p.info.update({"algo": algo, **info})
        out.append(p)
        infos.append(info)
    return out, infos


def choose_iterate(onp: Sequence[float], p_below: Sequence[float], rule: str, level: float) -> int:
    """``mmd``: the lowest on-policy MMD²; ``mmd-guarded``: the lowest among the start (iterate 0) and
    the iterates whose MMD² is below the start's in at least ``level`` of the bootstrap resamples;
    ``last``: the last iterate."""
    if rule == "last":
        return select_iterate(onp, "last")
    allowed = [i == 0 or rule == "mmd" or p >= level for i, p in enumerate(p_below)]
    return select_iterate([x if ok else np.nan for x, ok in zip(onp, allowed)], "lowest")


def run_fail(task: TrainInputs, cfg: FailSettings, algo: str,
             schedule: Callable[[TrainInputs, list[LearnerPolicy]], TrainResult]) -> TrainResult:
    """The BC start, then ``schedule`` (the loss on its schedule, from the given start) on all seeds
    at once (per-seed minibatches of a fixed width, simulators and forwards wherever rows are
    padded, so a seed's numbers do not depend on the others)."""
    start, bc = bc_start(task, cfg, algo)
    res = schedule(task, start)
    if bc is not None:
        kept_as_bc(res, bc)
    return res


def stochastic(task: TrainInputs, cfg: Any) -> Any:
    """FAIL needs π(a|s): a continuous learner whose head is "auto" becomes Gaussian."""
    bc = cfg.bc
    if not task.space.discrete and bc.policy.head == "auto":
        bc = replace(bc, policy=replace(bc.policy, head="gaussian"))
    return replace(cfg, bc=bc)
