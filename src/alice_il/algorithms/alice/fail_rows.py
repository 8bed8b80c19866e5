"""What the FAIL drivers share: the per-seed member record, building padded rows and
minibatches, the training step, and the BC start / selection / result plumbing.

* ``Member``: one seed of a FAIL run — its place in the batch, BC start, one-step simulator,
  minibatch stream, the expert's next states, the data it aggregated and what each iterate gave;
  ``setup`` builds them (and the per-seed feature map) from the demonstrations.
* Rows: ``pad`` stacks per-member arrays to (S, N, ...) (``fail_loss.Rows``), ``indices`` draws
  fixed-width per-member minibatches, ``sample_actions`` redraws K continuous actions per row,
  ``DemoRows`` are the optional BC term's rows.
* ``fit_fail``: Adam updates of a ``fail_loss.Objective`` with the adversary recomputed on each
  minibatch or held ``adversary_every`` updates, and the ``target_kl`` trust region.
* ``run_members`` (the BC start, then a driver on all members at once or, with ``target_kl``, one
  at a time), ``score_iterate`` and ``refit_members`` (an iterative driver's visit and refit),
  ``select`` (the selection rule over iterates), ``FAILResult`` and the registration helpers.

Batch independence: minibatches always have the configured width, every member has its own
simulator and stream, and wherever rows are padded a forward pass runs per member
(``EnsembleMLP.member_forward``), so a seed's numbers do not depend on the other members.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from alice_il import seeds as streams
from alice_il.algorithms.alice.fail_loss import (
    Embedding,
    Objective,
    Rows,
    approx_kl,
    batch,
    embed,
    kernel_next,
    next_inputs,
    onpolicy_mmd2_bootstrap,
    over_all_rows,
)
from alice_il.algorithms.alice.mmd import FeatureMap, make_feature_map
from alice_il.algorithms.alice.nextstate import Next, OneStep, require_states
from alice_il.algorithms.api import Trained, TrainInputs, TrainResult
from alice_il.algorithms.bc import train_bc
from alice_il.algorithms.fit import FastAdamW, _write_csv
from alice_il.algorithms.iterates import select_iterate
from alice_il.data import rollout
from alice_il.envs import Space, get_state
from alice_il.policies import (
    EnsembleMLP,
    LearnerPolicy,
    PolicyConfig,
    decode,
    features,
    imitation_loss,
    new_policies,
)
from alice_il.policies.heads import LOG_STD_RANGE, greedy, sample
from alice_il.policies.nonstationary import TimeIndexedPolicy
from alice_il.types import Trajectory, flatten

if TYPE_CHECKING:
    from alice_il.algorithms.alice.fail import FAILConfig

#: Said when an env without a simulator state is refused.
NO_STATE_HINT = "bc, bc-h, dagger and alice-cov with --param ratio_on=obs run on any env"

#: Resamples of an iterate's roll-out episodes behind the guarded selection's test.
BOOTSTRAP = 1000


@dataclass
class FAILResult:
    policies: list[Any]  # per seed: the selected policy (LearnerPolicy or TimeIndexedPolicy)
    info: list[dict[str, Any]]  # per seed: extra results-row fields
    history: list[dict[str, Any]] = field(default_factory=list)  # logged metrics rows
    init: list[LearnerPolicy] = field(default_factory=list)  # per seed: the BC start


@dataclass
class Member:
    """One seed of a FAIL run (see the module docstring)."""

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
    returns: list[float] = field(default_factory=list)  # per iterate: mean roll-out return
    div: list[float] = field(default_factory=list)  # per refit: the divergence estimate it reached
    env_steps: int = 0

    def aggregate(self, **blocks: np.ndarray) -> None:
        for key, block in blocks.items():
            self.data[key].append(block)

    def aggregated(self, key: str) -> np.ndarray:
        return np.concatenate(self.data[key])


def setup(demo_sets: Sequence[list[Trajectory]], env_id: str, space: Space, cfg: FAILConfig, seeds: Sequence[int],
          start: Sequence[LearnerPolicy], env_kwargs: dict[str, Any] | None,
          stream: int) -> tuple[int, FeatureMap, list[Member]]:
    """What every FAIL driver computes first: the horizon, the per-seed feature map fitted on the
    expert's next states, and the members (``stream``: which "fail-minibatch" stream they draw from)."""
    horizon = max(len(tr) for trajs in demo_sets for tr in trajs)
    ez = [next_inputs(trajs, cfg.kernel_input) for trajs in demo_sets]
    fmap = make_feature_map([z for z, _ in ez], seeds, kind=cfg.features, n_features=cfg.n_features,
                            bandwidth=cfg.bandwidth, standardize=cfg.standardize)
    members = [Member(m, s, p, OneStep(env_id, dict(env_kwargs or {}), cache=space.discrete),
                      streams.rng(s, "fail-minibatch", stream), z, t)
               for m, (s, p, (z, t)) in enumerate(zip(seeds, start, ez))]
    return horizon, fmap, members


def close(members: Sequence[Member]) -> None:
    for mem in members:
        mem.sim.close()


# ----------------------------------------------------------------------------------------------
# rows and minibatches


def pad(arrays: Sequence[np.ndarray], dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Per-member arrays (n_s, ...) -> one (S, max n_s, ...) tensor, zero-padded."""
    n = max(len(a) for a in arrays)
    shape = arrays[0].shape[1:]
    out = np.zeros((len(arrays), max(n, 1), *shape), dtype=arrays[0].dtype)
    for s, a in enumerate(arrays):
        out[s, : len(a)] = a
    return torch.from_numpy(out).to(dtype)


def indices(n: np.ndarray, width: int, rngs: Sequence[np.random.Generator]) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-member row indices (S, B) and validity mask: all rows if a member has ≤ B, else B draws.

    B is always ``width`` (short members are padded with invalid rows), so a member's minibatch
    tensors have the same shape whatever the other members hold."""
    b = int(width)
    idx = np.zeros((len(n), b), dtype=np.int64)
    valid = np.zeros((len(n), b), dtype=np.float32)
    for s, (ns, rng) in enumerate(zip(n, rngs)):
        if ns <= b:
            idx[s, :ns] = np.arange(ns)
            valid[s, :ns] = 1
        else:
            idx[s] = rng.integers(ns, size=b)
            valid[s] = 1
    return torch.from_numpy(idx), torch.from_numpy(valid)


def member_features(obs: np.ndarray, prev: np.ndarray, pcfg: PolicyConfig, space: Space, p: LearnerPolicy) -> np.ndarray:
    """Policy inputs normalised by the member's BC start."""
    return ((features(obs, prev, pcfg, space) - p.mean) / p.std).astype(np.float32)


def next_features(nx: Next, prev: np.ndarray, pcfg: PolicyConfig, space: Space,
                  p: LearnerPolicy) -> tuple[np.ndarray, np.ndarray]:
    """Discrete, the state–action adversary: the policy's inputs at every action's next observation
    (n, A, F), normalised by the member's BC start (``prev`` (n, k): the previous actions at s; at
    s'_a they are a followed by the k − 1 newest of them), and (n, A) 1 where s'_a did not terminate."""
    n, A = nx.terminated.shape
    acts = np.broadcast_to(np.arange(A, dtype=np.int64)[None, :, None], (n, A, 1))
    prev_next = np.concatenate([acts, np.broadcast_to(prev[:, None, : max(pcfg.history - 1, 0)],
                                                      (n, A, max(pcfg.history - 1, 0)))], axis=2)[..., : pcfg.history]
    obs = nx.obs.reshape(n * A, *nx.obs.shape[2:])
    x = member_features(obs, prev_next.reshape(n * A, pcfg.history), pcfg, space, p)
    return x.reshape(n, A, -1), (~nx.terminated).astype(np.float32)


def sample_actions(model: EnsembleMLP, rows: Rows, states: Sequence[np.ndarray], sims: Sequence[OneStep], K: int,
                   rngs: Sequence[np.random.Generator], pcfg: PolicyConfig, space: Space, kernel_input: str) -> Rows:
    """Continuous actions: draw K actions per row from the current policy and step the simulator."""
    zs, acts, logps = [], [], []
    for s, (st, rng) in enumerate(zip(states, rngs)):
        n = int(rows.n[s])
        with torch.no_grad():
            mean, log_std = decode(model.member_forward(s, rows.x[s, :n]), pcfg, space)
        assert log_std is not None
        a, lp = sample(mean.numpy(), log_std.numpy(), space, rng, K)
        nx = sims[s].step(st, np.clip(a, space.low, space.high))
        zs.append(kernel_next(nx, kernel_input))
        acts.append(a)
        logps.append(lp)
    return rows._replace(z=pad(zs), acts=pad(acts), logp_old=pad(logps))


@dataclass
class DemoRows:
    """The BC term's demonstration rows (only built when bc_weight > 0)."""

    x: torch.Tensor  # (S, M, F) normalised
    y: torch.Tensor  # (S, M, *A)
    n: np.ndarray

    @classmethod
    def of(cls, demo_sets: Sequence[list[Trajectory]], start: Sequence[LearnerPolicy], pcfg: PolicyConfig,
           space: Space) -> DemoRows:
        xs, ys = [], []
        for trajs, p in zip(demo_sets, start):
            tx = flatten(trajs, history=pcfg.history)
            xs.append(member_features(tx.obs, tx.prev_acts, pcfg, space, p))
            ys.append(tx.labels)
        return cls(pad(xs), pad(ys, torch.int64 if space.discrete else torch.float32), np.array([len(x) for x in xs]))

    def loss(self, model: EnsembleMLP, width: int, rngs: Sequence[np.random.Generator], pcfg: PolicyConfig,
             space: Space) -> torch.Tensor:
        """Per member (S,): the base imitation loss on a minibatch of demonstration rows."""
        di, _ = indices(self.n, width, rngs)
        ar = torch.arange(len(self.n))[:, None]
        return imitation_loss(model(self.x[ar, di]), self.y[ar, di], pcfg, space).mean(1)


# ----------------------------------------------------------------------------------------------
# the training step


def model_embed(model: EnsembleMLP, b: Rows, fmap: FeatureMap, pcfg: PolicyConfig, space: Space) -> Embedding:
    """The learner's embedding of minibatch ``b`` under ``model`` (with the state–action adversary's
    rows, ``b.xn``: also the policy at every action's next observation)."""
    out_next = None
    if b.xn is not None:
        S, B, A, F = b.xn.shape
        out_next = model(b.xn.reshape(S, B * A, F)).reshape(S, B, A, -1)
    return embed(model(b.x), b, fmap, pcfg, space, out_next)


def fit_fail(
    model: EnsembleMLP, rows: Rows, objective: Objective, cfg: FAILConfig, steps: int, pcfg: PolicyConfig,
    space: Space, rngs: Sequence[np.random.Generator], *, demo: DemoRows | None = None,
    resample: Callable[[Rows], Rows] | None = None, bar: Any = None,
) -> tuple[Rows, np.ndarray, np.ndarray, int]:
    """``steps`` Adam updates of ``objective`` on ``rows`` (plus ``cfg.bc_weight`` times the BC term on ``demo``).

    Returns the (possibly resampled) rows, the per-member mean loss and divergence estimate over
    the last quarter of the updates made, and how often ``target_kl`` triggered (a redraw through
    ``resample``, or without it the end of the fit).
    """
    S = len(rows.n)
    opt = FastAdamW(list(model.parameters()), cfg.learning_rate(space), 0.0)  # Adam: AdamW without weight decay
    held: torch.Tensor | None = None
    tail = max(1, steps // 4)
    loss_acc, div_acc = np.zeros(S), np.zeros(S)
    n_acc, triggered = 0, 0
    last = (np.zeros(S), np.zeros(S))
    for step in range(steps):
        if resample is not None and cfg.resample_every and step and step % cfg.resample_every == 0:
            rows = resample(rows)
        if cfg.adversary_every > 1 and step % cfg.adversary_every == 0:
            emb = over_all_rows(rows, lambda b: model_embed(model, b, objective.fmap, pcfg, space).emb)
            held = objective.held_witness(emb, rows)
        idx, valid = indices(rows.n, cfg.batch_size, rngs)
        b = batch(rows, idx)
        e = model_embed(model, b, objective.fmap, pcfg, space)
        if cfg.target_kl > 0 and e.ratio is not None and approx_kl(e.ratio, valid).max() > cfg.target_kl:
            triggered += 1
            if resample is None:
                break
            rows = resample(rows)
            if bar is not None:
                bar.update(1)
            continue
        loss, div = objective.minibatch(e, b, valid, idx, held)
        total = loss
        if demo is not None and cfg.bc_weight > 0:
            total = total + cfg.bc_weight * demo.loss(model, cfg.batch_size, rngs, pcfg, space)
        opt.zero_grad()
        total.sum().backward()
        opt.step()
        last = (loss.detach().numpy(), div.detach().numpy())
        if step >= steps - tail:
            loss_acc += last[0]
            div_acc += last[1]
            n_acc += 1
        if bar is not None:
            bar.update(1)
    if n_acc == 0:  # the fit ended (target_kl) before the tail: report its last update
        return rows, last[0], last[1], triggered
    return rows, loss_acc / n_acc, div_acc / n_acc, triggered


def refit_members(model: EnsembleMLP, rows: Rows, states: Sequence[np.ndarray], members: Sequence[Member],
                  objective: Objective, cfg: FAILConfig, pcfg: PolicyConfig, space: Space, *, demo: DemoRows | None,
                  bar: Any, history: list[dict[str, Any]], div_key: str) -> list[LearnerPolicy]:
    """One refit of an iterative driver: ``cfg.steps`` updates of ``objective`` on ``rows`` (continuous:
    K actions per row drawn from ``states[m]``, redrawn as configured); records each member's
    divergence (on it and, as ``div_key``, on its last history row); returns the new iterate."""
    resample = None
    if not space.discrete:
        sims, rngs = [m.sim for m in members], [m.rng for m in members]

        def resample(r: Rows) -> Rows:
            return sample_actions(model, r, states, sims, cfg.action_samples, rngs, pcfg, space, cfg.kernel_input)

        rows = resample(rows)
    _, loss, div, n_kl = fit_fail(model, rows, objective, cfg, cfg.steps, pcfg, space, [m.rng for m in members],
                                  demo=demo, resample=resample, bar=bar)
    for mem in members:
        mem.div.append(div[mem.index])
        history[mem.index - len(members)].update({"losses/surrogate": float(loss[mem.index]),
                                                  div_key: float(div[mem.index]), "fail/kl_redraws": n_kl})
    return snapshot(model, pcfg, space, members)


# ----------------------------------------------------------------------------------------------
# forward roll-ins: advanced in lock-step through the one-step simulators


@dataclass
class RollIns:
    """One member's forward roll-in episodes (advanced in lock-step through its one-step simulator)
    and the per-step policies fitted so far."""

    member: Member
    states: np.ndarray  # (E, ds) simulator states
    obs: np.ndarray  # (E, *O)
    prev: np.ndarray  # (E, k, *A) previous actions, newest first
    alive: np.ndarray  # (E,) not terminated yet
    snaps: list[dict[str, torch.Tensor]] = field(default_factory=list)  # π_0 … π_t
    div: list[float] = field(default_factory=list)  # per step: the fit's divergence estimate

    @classmethod
    def reset(cls, mem: Member, episodes: int, history: int, space: Space) -> RollIns:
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


# ----------------------------------------------------------------------------------------------
# starting, scoring, selecting


Driver = Callable[[Sequence[list[Trajectory]], str, Space, Any, list[int], list[LearnerPolicy], PolicyConfig,
                   "dict[str, Any] | None", bool], FAILResult]


def run_members(driver: Driver, algo: str, demo_sets: Sequence[list[Trajectory]], env_id: str, space: Space,
                cfg: FAILConfig, seeds: Sequence[int], *, env_kwargs: dict[str, Any] | None = None,
                init: Sequence[LearnerPolicy] | None = None, progress: bool = True,
                log_dir: str | Path | None = None) -> FAILResult:
    """The BC start (or ``init``), then ``driver`` on all members at once — or one at a time with
    ``target_kl`` (see ``per_member``) — and the history as ``<algo>_metrics.csv`` under ``log_dir``."""
    seeds = [int(s) for s in seeds]
    start, pcfg, bc = bc_start(demo_sets, space, cfg, seeds, init, progress, algo)
    if cfg.target_kl > 0:
        res = per_member(lambda m: driver([demo_sets[m]], env_id, space, cfg, [seeds[m]], [start[m]], pcfg, env_kwargs,
                                          progress), len(seeds), start)
    else:
        res = driver(demo_sets, env_id, space, cfg, seeds, start, pcfg, env_kwargs, progress)
    if bc is not None:
        res = kept_as_bc(res, bc)
    if log_dir is not None and res.history:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        _write_csv(Path(log_dir) / f"{algo.removeprefix('alice-').replace('-', '_')}_metrics.csv", res.history)
    return res


def bc_start(demo_sets: Sequence[list[Trajectory]], space: Space, cfg: FAILConfig, seeds: Sequence[int],
             init: Sequence[LearnerPolicy] | None, progress: bool,
             algo: str) -> tuple[list[LearnerPolicy], PolicyConfig, list[LearnerPolicy] | None]:
    """Checks, and the BC start. FAIL needs π(a|s): for continuous actions the start is by default the
    library's BC (MSE head) given a Gaussian head with its mean (``start = "bc"``, ``gaussian_head``;
    the BC policies are returned too, else None), or a Gaussian head fitted by NLL (``start = "nll"``)."""
    cfg.check()
    for trajs in demo_sets:
        require_states(trajs, algo)
    pcfg = cfg.bc.policy.resolved(space)
    if space.discrete != (pcfg.head == "categorical") or (not space.discrete and pcfg.head != "gaussian"):
        raise ValueError(f"{algo} needs a stochastic policy: head must be 'gaussian' for continuous actions "
                         f"(got {pcfg.head!r}); the runner sets it when head is 'auto'")
    bc = None
    if init is None and cfg.start == "bc" and not space.discrete:
        det = replace(cfg.bc, policy=replace(cfg.bc.policy, head="deterministic"))
        bc = train_bc(demo_sets, space, det, seeds, progress=progress).policies
        init = [gaussian_head(p, trajs, pcfg) for p, trajs in zip(bc, demo_sets)]
    elif init is None:
        init = train_bc(demo_sets, space, cfg.bc, seeds, progress=progress).policies
    if len(init) != len(seeds):
        raise ValueError(f"got {len(init)} initial policies for {len(seeds)} seeds")
    return list(init), pcfg, bc


def kept_as_bc(res: FAILResult, bc: Sequence[LearnerPolicy]) -> FAILResult:
    """``start = "bc"``: a member whose selection kept the start (iterate 0) returns the library's BC
    policy itself — its Gaussian copy acts the same only to float rounding, which a chaotic task's
    returns can amplify — so such a row is BC's bit for bit; the start is evaluated as BC too."""
    policies = list(res.policies)
    for m, info in enumerate(res.info):
        if info.get("selected_iterate") == 0:
            bc[m].info.update(policies[m].info)
            policies[m] = bc[m]
    return FAILResult(policies, res.info, res.history, list(bc))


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


def ensemble(policies: Sequence[LearnerPolicy]) -> EnsembleMLP:
    """The members' policies as one trainable ensemble."""
    p0 = policies[0]
    return EnsembleMLP.from_members([p.model.member_state(0) for p in policies], p0.model.sizes, p0.cfg.activation)


def snapshot(model: EnsembleMLP, pcfg: PolicyConfig, space: Space, members: Sequence[Member]) -> list[LearnerPolicy]:
    """The ensemble's current weights as one policy per member (with its BC start's normalisation)."""
    return new_policies(pcfg, space, np.stack([m.start.mean for m in members]), np.stack([m.start.std for m in members]),
                        model)


def score_iterate(mem: Member, i: int, policy: LearnerPolicy, env_id: str, env_kwargs: dict[str, Any] | None,
                  cfg: FAILConfig, fmap: FeatureMap, joint_e: torch.Tensor, horizon: int,
                  t0: float) -> tuple[list[Trajectory], dict[str, Any]]:
    """Roll out a member's iterate ``i`` (its training roll-ins), record its return and on-policy
    MMD² (``joint_e``: the expert's joint bucket embeddings); returns the roll-outs and the history row."""
    trajs = rollout(env_id, policy, cfg.episodes, seed=streams.reset_seed(mem.seed, "fail-rollout", i),
                    env_kwargs=env_kwargs, record_states=True)
    mem.env_steps += sum(len(tr) for tr in trajs)
    mem.returns.append(float(np.mean([tr.ret for tr in trajs])))
    onp, boot = onpolicy_mmd2_bootstrap(fmap, mem.index, trajs, joint_e[mem.index], horizon, cfg.time_buckets,
                                        cfg.kernel_input, streams.rng(mem.seed, "fail-bootstrap", i), BOOTSTRAP)
    mem.onp.append(onp)
    mem.boot.append(boot)
    row = {"iteration": i, "seed": mem.seed, "mmd2/onpolicy": mem.onp[-1], "charts/rollout_return": mem.returns[-1],
           "time_s": time.perf_counter() - t0}
    return trajs, row


def select(algo: str, cfg: FAILConfig, iterates: list[list[LearnerPolicy]], members: Sequence[Member],
           fmap: FeatureMap, extra: Sequence[dict[str, Any]]) -> tuple[list[LearnerPolicy], list[dict[str, Any]]]:
    """Per member, the iterate chosen by the selection rule (``FAILConfig.selection``), with the
    logged evidence of every iterate (``iterate_p_below_start``: the share of bootstrap resamples
    whose MMD² is below the start's, the guarded rule's test)."""
    rule = cfg.selection_rule(members[0].start.space)
    out, infos = [], []
    for mem, ext in zip(members, extra):
        p_below = [float(np.mean(b < mem.boot[0])) for b in mem.boot]
        c = choose_iterate(mem.onp, p_below, rule, cfg.guard_level)
        info = {
            "expert_queries": 0, "variant": "iterative", "selection": rule, "selected_iterate": c,
            "mmd2": float(mem.onp[c]), "iterate_mmd2": [float(x) for x in mem.onp],
            "iterate_p_below_start": p_below, "iterate_returns": [float(x) for x in mem.returns],
            "loss": float(mem.div[-1]) if cfg.iterations else None,
            "iterate_loss": [float(x) for x in mem.div], "env_steps": int(mem.env_steps),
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


def per_member(run: Callable[[int], FAILResult], n: int, start: list[LearnerPolicy]) -> FAILResult:
    """Run a FAIL driver for each member on its own and merge the results.

    The drivers train S members at once with per-member minibatches of a fixed width, per-member
    simulators and per-member forwards wherever rows are padded to the longest member, so a seed's
    numbers do not depend on the others — except the ``target_kl`` trust region, whose stop and
    redraw decisions act on the whole batch: with it, members run one at a time.
    """
    parts = [run(m) for m in range(n)]
    return FAILResult([p for r in parts for p in r.policies], [i for r in parts for i in r.info],
                      [h for r in parts for h in r.history], start)


# ----------------------------------------------------------------------------------------------
# registration helpers


def stochastic(task: TrainInputs, cfg: Any) -> Any:
    """FAIL needs π(a|s): a continuous learner whose head is "auto" becomes Gaussian."""
    bc = cfg.bc
    if not task.space.discrete and bc.policy.head == "auto":
        bc = replace(bc, policy=replace(bc.policy, head="gaussian"))
    return replace(cfg, bc=bc)


def trained(res: FAILResult) -> TrainResult:
    """Each member's policy with its BC start evaluated beside it (``init_return``, ``init_mismatch``)."""
    return TrainResult([Trained(p, dict(info), {"init": init}) for p, info, init in zip(res.policies, res.info, res.init)],
                       res.history)
