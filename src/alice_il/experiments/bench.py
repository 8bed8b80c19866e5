"""``alice-il bench``: run every cell of a suite (resumable), then write the report."""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from alice_il.experiments.backends import Job, check_backend, compute, run_jobs
from alice_il.experiments.config import ConfigError, RunConfig, to_dict
from alice_il.experiments.provenance import code_digest
from alice_il.experiments.ray_backend import cluster_address
from alice_il.experiments.report import markdown, plot, write_csv
from alice_il.experiments.runner import cell_keys, config_key, refs_key
from alice_il.experiments.store import Store
from alice_il.experiments.suites import load_suite
from alice_il.experiments.suites import seed_list as parse_seeds
from alice_il.experiments.validate import check_suite, report_dir
from alice_il.utils import atomic_write_text, data_dir, stable_hash


def run_suite(
    name: str,
    *,
    seeds: int | list[int] | None = None,
    seed_start: int | None = None,
    out: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    store: Store | None = None,
    progress: bool = True,
    workers: int | None = None,
    batch_seeds: bool = True,
    report_only: bool = False,
    reuse_stale: bool = False,
    backend: str = "local",
    address: str | None = None,
) -> Path:
    """Run (or resume) a suite and write ``report.md``, ``results.csv`` and plots into ``out``.

    Only the seeds without a stored row (same config, code and expert) are computed; with
    ``reuse_stale`` a stored row of the same config from other code or another expert is taken
    instead, and the report marks it. Jobs (a cell's missing seeds, trained as one batched model
    unless ``batch_seeds`` is False) run on ``backend`` (``backends.run_jobs``): ``local`` —
    ``workers`` spawned processes (default ``$ALICE_IL_WORKERS`` or one per core), each
    single-threaded — or ``ray`` (``address``: a cluster, ``ray_backend.cluster_address``; default a Ray on
    loopback for the run). A bad or unreachable address fails before any work. This process alone
    writes the store, committing each job's seeds in one transaction as it finishes, so an
    interrupted suite resumes where it stopped. Rows do not depend on the backend, ``workers`` or
    the batching. A job being computed by another live ``bench`` process (a claim in the store)
    is not computed again: this run waits for its rows.
    ``report_only`` writes the report from the rows already stored and runs nothing; the report
    then lists the cells still missing.
    ``seeds`` replaces the suite's seeds: a count ``n`` (seeds ``seed_start`` .. ``seed_start + n - 1``)
    or an explicit list; ``seed_start`` alone keeps the suite's count from a new first seed (a
    confirmation block, e.g. 1000).
    ``scaling`` is not a grid of cells but the exact toy-MDP experiment (``experiments.scaling``).
    """
    check_backend(backend, address)
    # a bad or unreachable cluster address fails here, before any work
    remote = backend == "ray" and not report_only and cluster_address(address) is not None
    if name == "scaling":
        from alice_il.experiments.scaling import run_scaling

        return run_scaling(Path(out) if out else data_dir() / "reports" / "scaling", progress=progress)
    suite = load_suite(name, overrides=overrides)
    seed_list = suite_seeds(suite.seeds, seeds, seed_start)
    check_suite(suite, seed_list, store, workers, write=not report_only)  # every cell, before the first runs
    out_dir = report_dir(suite.name, out)
    out_dir.mkdir(parents=True, exist_ok=True)
    store = store or Store()
    t0 = time.perf_counter()
    plan = [_Cell(c, cell_keys(c, seed_list)) for c in suite.cells]
    for pc in plan:
        pc.lookup(store, reuse_stale)
        if not report_only:  # a stored row of another suite (or of `run`) now belongs to this one too
            store.add_member([pc.keys[s] for s, r in pc.rows.items() if not r.get("stale")], suite.name)
    if report_only:
        if not any(pc.rows for pc in plan):  # an empty report would replace a real one in out_dir
            raise ConfigError(f"--report-only: no stored rows of suite {suite.name!r} for this code in {store.path}; "
                              f"run `alice-il bench {suite.name}` first (or add --reuse-stale for rows of other code)")
        return _write_report(suite, plan, out_dir, partial=True)
    # workers of a remote cluster cannot write into this machine's folders: only local jobs log
    log_root = None if remote else str(out_dir / "logs")
    jobs = [Job(pc.cfg, tuple(group), _cached_refs(store, pc.cfg), log_root)
            for pc in plan for group in _groups(pc.missing(), batch_seeds)]
    n_workers = default_workers() if workers is None else max(1, int(workers))
    bar = tqdm(total=len(jobs), desc=f"suite {suite.name} ({sum(len(j.seeds) for j in jobs)} rows to run, "
               f"{backend} backend, {min(n_workers, max(1, len(jobs)))} workers)", disable=None if progress else True)
    by_cell = {id(pc.cfg): pc for pc in plan}
    mine, theirs = _claim(store, jobs, by_cell)
    stop_heartbeat = _start_heartbeat(store.path, [by_cell[id(j.cell)].job_id(j.seeds) for j in mine])

    def on_done(i: int, rows: list[dict[str, Any]]) -> None:
        job = mine[i]
        pc = by_cell[id(job.cell)]
        store.put_many([(pc.keys[r["seed"]], config_key(r["config"]), r["config"], r) for r in rows], suite.name)
        store.release([pc.job_id(job.seeds)])
        if rows:
            store.put_ref(refs_key(job.cell, rows[0].get("expert_digest")),
                          [rows[0]["expert_return_mean"], rows[0]["random_return_mean"]])
        for r in rows:
            pc.rows[r["seed"]] = r
        bar.set_postfix_str(f"done {job.cell.env} {job.cell.preset or ''} {job.cell.algo}")
        bar.update(1)

    try:
        run_jobs(mine, on_done, backend=backend, workers=n_workers, address=address)
    finally:
        stop_heartbeat()
        store.release([by_cell[id(j.cell)].job_id(j.seeds) for j in mine])
    _await_others(store, theirs, by_cell, suite.name, bar)
    bar.close()
    return _write_report(suite, plan, out_dir, wall_s=time.perf_counter() - t0)


@dataclass
class _Cell:
    """A suite cell's row keys and, per seed, its stored (or stale, or newly computed) row."""

    cfg: RunConfig
    keys: dict[int, str]
    rows: dict[int, dict[str, Any]] = field(default_factory=dict)

    def lookup(self, store: Store, reuse_stale: bool) -> None:
        for s, k in self.keys.items():
            row = store.get(k)
            if row is None and reuse_stale:
                old = store.latest_for_config(config_key(to_dict(replace(self.cfg, seed=s))))
                row = None if old is None else {**old, "stale": True}
            if row is not None:
                self.rows[s] = row

    def missing(self) -> list[int]:
        return [s for s in self.keys if s not in self.rows]

    def job_id(self, seeds: tuple[int, ...]) -> str:
        return stable_hash(sorted(self.keys[s] for s in seeds), n=20)


def _groups(seeds: list[int], batch: bool) -> list[list[int]]:
    if not seeds:
        return []
    return [seeds] if batch else [[s] for s in seeds]


def _cached_refs(store: Store, cfg: RunConfig) -> tuple[float, float] | None:
    from alice_il.experiments.runner import _expert_digest_of

    got = store.ref(refs_key(cfg, _expert_digest_of(cfg.expert, cfg.env)))
    return None if not got else (float(got[0]), float(got[1]))


def _claim(store: Store, jobs: list[Job], by_cell: dict[int, _Cell]) -> tuple[list[Job], list[Job]]:
    """Split jobs into those this process claimed and those another live bench process holds."""
    mine: list[Job] = []
    theirs: list[Job] = []
    for j in jobs:
        (mine if store.claim(by_cell[id(j.cell)].job_id(j.seeds)) else theirs).append(j)
    return mine, theirs


def _start_heartbeat(path: Path, job_ids: list[str], every: float = 30.0) -> Any:
    """Refresh this process's claims until the returned function is called."""
    stop = threading.Event()

    def beat() -> None:
        s = Store(path)
        try:
            while not stop.wait(every):
                s.heartbeat(job_ids)
        finally:
            s.close()

    t = threading.Thread(target=beat, daemon=True)
    t.start()

    def halt() -> None:
        stop.set()
        t.join(timeout=5)

    return halt


def _await_others(store: Store, theirs: list[Job], by_cell: dict[int, _Cell], suite: str, bar: Any,
                  poll: float = 2.0) -> None:
    """Wait for the jobs another bench process claimed; compute any whose claimant died."""
    pending = list(theirs)
    while pending:
        still = []
        for job in pending:
            pc = by_cell[id(job.cell)]
            got = {s: store.get(pc.keys[s]) for s in job.seeds}
            if all(got.values()):
                rows = [r for r in got.values() if r]
                store.add_member([pc.keys[s] for s in job.seeds], suite)
            elif store.claimed_by_other(pc.job_id(job.seeds)) or not store.claim(pc.job_id(job.seeds)):
                still.append(job)
                continue
            else:  # its claimant died before finishing: compute it here
                rows = compute(job)
                store.put_many([(pc.keys[r["seed"]], config_key(r["config"]), r["config"], r) for r in rows], suite)
                store.release([pc.job_id(job.seeds)])
            pc.rows.update({r["seed"]: r for r in rows})
            bar.update(1)
        pending = still
        if pending:
            time.sleep(poll)


def _write_report(suite: Any, plan: list[_Cell], out_dir: Path, *, partial: bool = False,
                  wall_s: float | None = None) -> Path:
    rows = [pc.rows[s] for pc in plan for s in pc.keys if s in pc.rows]
    missing = []
    for pc in plan:
        if len(pc.rows) < len(pc.keys):
            c = pc.cfg
            label = " ".join(str(x) for x in (c.env, c.preset, c.algo, c.params, f"demos={c.demos}") if x)
            missing.append(f"- {label}: {len(pc.rows)}/{len(pc.keys)} seeds")
    write_csv(rows, out_dir / "results.csv")
    if rows:
        plot(rows, out_dir)
    desc = suite.description
    stale = [r for r in rows if r.get("stale")]
    if stale:
        digests = sorted({f"{r.get('algo')} {r.get('code_digest')}" for r in stale})
        now = sorted({f"{r.get('algo')} {code_digest(str(r.get('algo')))}" for r in stale})
        desc += (f"\n\n**{len(stale)} of {len(rows)} rows are stale** (reused with `--reuse-stale` from other code or "
                 f"another expert: code {', '.join(digests)}; this code is {', '.join(now)}).")
    if partial and missing:
        desc += "\n\n**Partial report** (written with `--report-only`): cells not yet run or incomplete:\n\n" + "\n".join(missing)
    atomic_write_text(out_dir / "report.md", markdown(rows, f"Suite `{suite.name}`", desc, wall_s=wall_s))
    return out_dir


def suite_seeds(suite_seeds: list[int], seeds: int | list[int] | None, seed_start: int | None) -> list[int]:
    """The seeds to run: the suite's, or ``seeds`` (a count or a list); ``seed_start`` shifts a count."""
    if seeds is None and seed_start is None:
        return list(suite_seeds)
    if seeds is None:  # --seed-start alone: the suite's number of seeds, from seed_start
        seeds = len(suite_seeds)
    if isinstance(seeds, list) and seed_start is not None:
        raise ConfigError("give either an explicit seed list or --seed-start with a count, not both")
    if seed_start is not None and (isinstance(seed_start, bool) or not isinstance(seed_start, int) or seed_start < 0):
        raise ConfigError(f"--seed-start must be a non-negative integer, got {seed_start!r}")
    return parse_seeds(seeds, "--seeds", start=seed_start or 0)


def default_workers() -> int:
    env = os.environ.get("ALICE_IL_WORKERS")
    if env:
        return max(1, int(env))
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))
