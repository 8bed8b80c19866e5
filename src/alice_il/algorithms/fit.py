"""Seed-batched supervised fitting shared by BC, BC+H, DAgger and ALICE-Cov.

S members (seeds) train as one ``EnsembleMLP``: member s has its own initialisation (torch seed
s), its own data (``train_idx[s]`` / ``val_idx[s]`` into a shared pool of rows), its own
minibatch stream (numpy seed s), its own optional per-row weights, and its own best-on-
validation checkpoint. Adam and weight decay act element-wise, so each member follows the same
trajectory as a lone run with that seed, up to floating-point summation order.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from alice_il import seeds as streams
from alice_il.algorithms import fit_cache
from alice_il.algorithms.api import Trained, TrainResult
from alice_il.envs import Space
from alice_il.learner_config import FitConfig as FitConfig  # re-exported (importable without torch)
from alice_il.policies import (
    EnsembleMLP,
    LearnerPolicy,
    PolicyConfig,
    feature_dim,
    imitation_loss,
    new_policies,
    out_dim,
)


def _normaliser(x: np.ndarray, standardize: str = "feature") -> tuple[np.ndarray, np.ndarray]:
    if standardize == "none":
        return np.zeros(x.shape[1], np.float32), np.ones(x.shape[1], np.float32)
    mean = x.mean(0)
    std = x.std(0)
    if standardize == "global":  # one scale for every feature: sqrt of the mean per-feature variance
        std = np.full_like(std, np.sqrt(np.mean(std.astype(np.float64) ** 2)))
    return mean.astype(np.float32), np.where(std < 1e-6, 1.0, std).astype(np.float32)


def fit_policies(
    X: np.ndarray,
    Y: np.ndarray,
    train_idx: Sequence[np.ndarray],
    val_idx: Sequence[np.ndarray],
    seeds: Sequence[int],
    pcfg: PolicyConfig,
    space: Space,
    fcfg: FitConfig,
    *,
    weights: np.ndarray | None = None,
    init: list[LearnerPolicy] | None = None,
    loss: Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor] | None = None,
    progress: bool = True,
    log_dir: str | Path | None = None,
    desc: str = "fit",
) -> TrainResult:
    """Fit S policies on rows of features ``X`` (N, F) and labels ``Y`` (N, *A): one member each,
    with ``best_val`` (its validation loss at the returned weights) and ``best_step`` in its info
    (and in its policy's), and the fit's history rows.

    ``weights`` (S, N) or (N,) are per-row loss weights (ALICE-Cov); validation uses the same
    weights. ``init`` warm-starts from existing policies (their normalisation is kept).
    ``loss(out, labels, w)`` -> per-row loss (already multiplied by ``w`` when it uses it, e.g.
    ``alice_il.algorithms.alice.losses.cov(base(...))``); the default is the base imitation loss
    times ``w``. Training minimises the minibatch mean; validation reports sum / sum(w).
    Under an active ``fit_cache`` (and without ``log_dir``), members fitted before are read from
    it and only the others train, as one batch: the same numbers (batch independence).
    """
    pcfg = pcfg.resolved(space)
    _check_rows(X, train_idx, pcfg, space)
    cache = fit_cache.active() if log_dir is None else None
    keys = None if cache is None else cache.keys(X, Y, train_idx, val_idx, seeds, pcfg, space, fcfg, weights, init, loss)
    if cache is None or keys is None:
        return _fit(X, Y, train_idx, val_idx, seeds, pcfg, space, fcfg, weights, init, loss, progress, log_dir, desc)
    sizes = [X.shape[1], *pcfg.hidden, out_dim(pcfg, space)]
    got, todo = fit_cache.load(cache, keys, sizes)
    if todo:
        W = weights if weights is None or np.ndim(weights) < 2 or len(weights) == 1 else np.asarray(weights)[todo]
        res = _fit(X, Y, [train_idx[m] for m in todo], [val_idx[m] for m in todo], [seeds[m] for m in todo], pcfg,
                   space, fcfg, W, None if init is None else [init[m] for m in todo], loss, progress, None, desc)
        for j, m in enumerate(todo):
            got[m] = member = fit_cache.Entry.of(res.members[j], [r for r in res.history if r["member"] == j])
            cache.put(keys[m], member)
    by_key = {k: g for k, g in zip(keys, got) if g is not None}  # a repeated key: its first member's fit
    return fit_cache.assemble([by_key[k] for k in keys], pcfg, space, sizes)


def _fit(X: np.ndarray, Y: np.ndarray, train_idx: Sequence[np.ndarray], val_idx: Sequence[np.ndarray],
         seeds: Sequence[int], pcfg: PolicyConfig, space: Space, fcfg: FitConfig, weights: np.ndarray | None,
         init: list[LearnerPolicy] | None, loss: Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor] | None,
         progress: bool, log_dir: str | Path | None, desc: str) -> TrainResult:
    """``fit_policies`` without the cache: every member trains."""
    model, mean, std = _start(X, train_idx, seeds, pcfg, space, fcfg.standardize, init)
    rows = _Rows.of(X, Y, weights, mean, std, val_idx, pcfg, space, loss)
    best = _Best.start(len(seeds), model, rows.val_losses(model) if init is not None else None)
    opt = FastAdamW(list(model.parameters()), lr=fcfg.lr, weight_decay=fcfg.weight_decay)
    rngs = [streams.rng(s, "minibatch") for s in seeds]
    log = _Log(log_dir, seeds)
    bar = tqdm(total=fcfg.steps, desc=desc, disable=None if progress else True, leave=False, mininterval=1.0)
    step = 0
    while step < fcfg.steps:
        n = min(fcfg.eval_every, fcfg.steps - step)
        train_loss = _train_chunk(model, opt, rows, train_idx, rngs, n, fcfg.batch_size)
        step += n
        vl = rows.val_losses(model)
        best.update(model, vl, step)
        log.add(step, train_loss, vl)
        bar.update(n)
        bar.set_postfix(train=f"{train_loss.mean():.4f}", val=f"{np.nanmean(vl) if not np.all(np.isnan(vl)) else float('nan'):.4f}")
    bar.close()
    log.close()
    if fcfg.checkpoint == "best-val":
        best.restore(model)
        best_val, best_step = best.val, best.step
    else:  # "final": the last step's weights; report their validation loss
        best_val, best_step = rows.val_losses(model), np.full(len(seeds), step, dtype=np.int64)
    policies = new_policies(pcfg, space, mean, std, model)
    for s, pol in enumerate(policies):
        pol.info.update({"seed": int(seeds[s]), "best_val": float(best_val[s]), "best_step": int(best_step[s]), "steps": fcfg.steps})
    return TrainResult([_member(p) for p in policies], log.history)


def _member(policy: LearnerPolicy) -> Trained:
    return Trained(policy, {"best_val": policy.info["best_val"], "best_step": policy.info["best_step"]})


def learners(res: TrainResult) -> list[LearnerPolicy]:
    """A fit's policies, typed as the learner policies ``fit_policies`` returns."""
    out = [m.policy for m in res.members]
    assert all(isinstance(p, LearnerPolicy) for p in out)
    return out  # type: ignore[return-value]


def _check_rows(X: np.ndarray, train_idx: Sequence[np.ndarray], pcfg: PolicyConfig, space: Space) -> None:
    if X.shape[1] != feature_dim(pcfg, space):
        raise ValueError(f"features have {X.shape[1]} columns, the policy expects {feature_dim(pcfg, space)}")
    if np.any([len(ix) == 0 for ix in train_idx]):
        raise ValueError("a member has no training rows")


def _start(X: np.ndarray, train_idx: Sequence[np.ndarray], seeds: Sequence[int], pcfg: PolicyConfig, space: Space,
           standardize: str, init: list[LearnerPolicy] | None) -> tuple[EnsembleMLP, np.ndarray, np.ndarray]:
    """The ensemble and each member's normaliser (mean, std: (S, F)): copied from the ``init``
    policies, or fresh (member s initialised from its own torch seed, scaled by its own training rows)."""
    sizes = [X.shape[1], *pcfg.hidden, out_dim(pcfg, space)]
    if init is not None:
        model = EnsembleMLP.from_members([p.model.member_state(0) for p in init], sizes, pcfg.activation)
        return model, np.stack([p.mean for p in init]), np.stack([p.std for p in init])
    model = EnsembleMLP(sizes, len(seeds), pcfg.activation, seeds=[streams.torch_seed(s, "init") for s in seeds])
    stats = [_normaliser(X[ix], standardize) for ix in train_idx]
    return model, np.stack([m for m, _ in stats]), np.stack([s for _, s in stats])


@dataclass
class _Rows:
    """The fit's rows as tensors, and the per-row loss on them."""

    Xn: torch.Tensor  # (S, F, N): feature-major copy of each member's normalised rows; a minibatch gathers columns
    Y: torch.Tensor  # (N, *A)
    W: torch.Tensor | None  # (S, N) per-row weights
    val: list[torch.Tensor]  # each member's validation rows
    member: torch.Tensor  # (S, 1): member indices, to gather each member's weights
    pcfg: PolicyConfig
    space: Space
    loss: Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor] | None

    @classmethod
    def of(cls, X: np.ndarray, Y: np.ndarray, weights: np.ndarray | None, mean: np.ndarray, std: np.ndarray,
           val_idx: Sequence[np.ndarray], pcfg: PolicyConfig, space: Space,
           loss: Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None], torch.Tensor] | None) -> _Rows:
        W = None if weights is None else np.broadcast_to(np.asarray(weights, dtype=np.float32), (len(mean), len(X)))
        Xn = torch.from_numpy(np.ascontiguousarray(((X[None] - mean[:, None]) / std[:, None]).astype(np.float32).transpose(0, 2, 1)))
        return cls(Xn, torch.from_numpy(np.array(Y)),  # own, writable copies: inputs may be read-only views
                   None if W is None else torch.from_numpy(np.array(W)),
                   [torch.from_numpy(np.asarray(v, dtype=np.int64)) for v in val_idx], torch.arange(len(mean))[:, None],
                   pcfg, space, loss)

    def row_loss(self, o: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
        if self.loss is not None:
            return self.loss(o, y, w)
        lv = imitation_loss(o, y, self.pcfg, self.space)
        return lv if w is None else lv * w

    def minibatch_loss(self, model: EnsembleMLP, rows: torch.Tensor) -> torch.Tensor:
        """Per-row loss (S, B) of each member on its own minibatch ``rows`` (S, B)."""
        S = len(rows)
        out = model.forward_t(torch.gather(self.Xn, 2, rows[:, None, :].expand(S, self.Xn.shape[1], rows.shape[1]))).transpose(1, 2)
        return self.row_loss(out, self.Y[rows], self.W[self.member, rows] if self.W is not None else None)

    def val_losses(self, model: EnsembleMLP) -> np.ndarray:
        """Each member's validation loss (NaN without validation rows)."""
        out = np.full(len(self.val), np.nan)
        with torch.no_grad():
            for s, v in enumerate(self.val):
                if len(v) == 0:
                    continue
                o = model.member_forward(s, self.Xn[s][:, v].T)
                w = self.W[s, v] if self.W is not None else None
                lv = self.row_loss(o, self.Y[v], w)
                out[s] = float(lv.sum() / w.sum()) if w is not None else float(lv.mean())
        return out


def _train_chunk(model: EnsembleMLP, opt: FastAdamW, rows: _Rows, train_idx: Sequence[np.ndarray],
                 rngs: list[np.random.Generator], n: int, batch_size: int) -> np.ndarray:
    """``n`` Adam steps; returns each member's mean training loss over them."""
    # per-member minibatch indices for the whole chunk, from each member's own stream
    idx = np.stack([ix[rng.integers(len(ix), size=(n, batch_size))] for ix, rng in zip(train_idx, rngs)], axis=1)
    idx_t = torch.from_numpy(idx)  # (n, S, B)
    running = torch.zeros(len(train_idx))
    for i in range(n):
        per_member = rows.minibatch_loss(model, idx_t[i]).mean(1)
        opt.zero_grad()
        per_member.sum().backward()
        opt.step()
        running += per_member.detach()
    return (running / n).numpy()


@dataclass
class _Best:
    """Each member's best validation loss so far, its step and its weights (the ensemble's
    parameters, of which only improved members' blocks are updated)."""

    val: np.ndarray  # (S,)
    step: np.ndarray  # (S,)
    state: list[torch.Tensor]

    @classmethod
    def start(cls, S: int, model: EnsembleMLP, warm_val: np.ndarray | None) -> _Best:
        """A warm start (its validation losses ``warm_val``) is itself a checkpoint candidate: never return worse than it."""
        val = np.full(S, np.inf) if warm_val is None else np.where(np.isnan(warm_val), np.inf, warm_val)
        return cls(val, np.zeros(S, dtype=np.int64), [p.detach().clone() for p in model.parameters()])

    def update(self, model: EnsembleMLP, vl: np.ndarray, step: int) -> None:
        improved = np.where(np.isnan(vl), True, vl < self.val)
        with torch.no_grad():
            mask = torch.from_numpy(improved)
            for b, p in zip(self.state, model.parameters()):
                b[mask] = p.detach()[mask]
        self.val = np.where(improved, np.nan_to_num(vl, nan=-np.inf), self.val)
        self.step = np.where(improved, step, self.step)

    def restore(self, model: EnsembleMLP) -> None:
        with torch.no_grad():
            for b, p in zip(self.state, model.parameters()):
                p.copy_(b)


class _Log:
    """The fit's history: a row per member and chunk, mirrored to TensorBoard (when installed)
    and written to ``metrics.csv`` in ``log_dir`` on ``close``."""

    def __init__(self, log_dir: str | Path | None, seeds: Sequence[int]) -> None:
        self.dir = None if log_dir is None else Path(log_dir)
        self.seeds = seeds
        self.history: list[dict] = []
        self.writer = None
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.writer = SummaryWriter(str(self.dir))
            except ImportError:  # tensorboard is optional at run time
                self.writer = None

    def add(self, step: int, train_loss: np.ndarray, vl: np.ndarray) -> None:
        for s, seed in enumerate(self.seeds):
            row = {"step": step, "member": s, "seed": int(seed), "losses/train": float(train_loss[s]), "losses/val": float(vl[s])}
            self.history.append(row)
            if self.writer is not None:
                self.writer.add_scalar(f"seed{seed}/losses/train", row["losses/train"], step)
                self.writer.add_scalar(f"seed{seed}/losses/val", row["losses/val"], step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.dir is not None:
            _write_csv(self.dir / "metrics.csv", self.history)


class FastAdamW:
    """AdamW (decoupled weight decay, torch's defaults β = (0.9, 0.999), ε = 1e-8) with no
    per-step Python bookkeeping.

    ``torch.optim.AdamW.step()`` spends ≈ 115 µs per call in Python here (a 7-seed (64,) BC step
    is ≈ 850 µs in all). This keeps the state itself and calls torch's fused AdamW kernel
    (``torch._fused_adamw_``, the one ``AdamW(fused=True)`` uses: identical updates, test). Where a
    torch build lacks that private kernel it falls back to the public functional
    ``torch.optim.adamw.adamw`` (single-tensor path; same maths, not bit-identical to the kernel).
    Element-wise on parameters whose member blocks are padded (``policies.MEMBER_ALIGN``), so a
    member's update does not depend on how many members share the tensors.
    """

    def __init__(self, params: list[torch.Tensor], lr: float, weight_decay: float, *, use_kernel: bool = True) -> None:
        self.params = params
        self.exp_avg = [torch.zeros_like(p) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in params]
        self.steps = [torch.zeros((), dtype=torch.float32) for _ in params]
        self.hyper = {"lr": float(lr), "beta1": 0.9, "beta2": 0.999, "weight_decay": float(weight_decay), "eps": 1e-8}
        self.kernel = getattr(torch, "_fused_adamw_", None) if use_kernel else None

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in self.params]
        if self.kernel is not None:
            torch._foreach_add_(self.steps, 1)
            self.kernel(self.params, grads, self.exp_avg, self.exp_avg_sq, [], self.steps, amsgrad=False,
                        maximize=False, grad_scale=None, found_inf=None, **self.hyper)
            return
        from torch.optim.adamw import adamw

        h = self.hyper
        adamw(self.params, grads, self.exp_avg, self.exp_avg_sq, [], self.steps, foreach=False, fused=False,
              amsgrad=False, maximize=False, lr=h["lr"], beta1=h["beta1"], beta2=h["beta2"],
              weight_decay=h["weight_decay"], eps=h["eps"])


def _write_csv(path: Path, rows: list[dict]) -> None:
    from alice_il.utils import atomic_path

    if not rows:
        return
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def split_by_trajectory(traj_ids: np.ndarray, seed: int, val_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (train, val) with whole trajectories held out (seeded)."""
    ids = np.unique(traj_ids)
    rng = streams.rng(seed, "val-split")
    ids = rng.permutation(ids)
    n_val = int(round(val_fraction * len(ids)))
    if val_fraction > 0 and len(ids) >= 2:
        n_val = min(max(n_val, 1), len(ids) - 1)
    else:
        n_val = 0
    val_ids = ids[:n_val]
    is_val = np.isin(traj_ids, val_ids)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)
