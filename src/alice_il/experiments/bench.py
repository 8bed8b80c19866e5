"""``alice-il bench``: run every cell of a suite (resumable), then write the report."""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from alice_il.experiments.backends import Job, check_backend, check_start_by, compute, failure_of, run_jobs
from alice_il.experiments.config import CellFailed, ConfigError, RunConfig, check_range, from_dict, to_dict
from alice_il.experiments.provenance import code_digest
from alice_il.experiments.ray_backend import cluster_address
from alice_il.experiments.store import Store
from alice_il.experiments.suites import MAX_CELL_TIMEOUT, SCALING, load_suite
from alice_il.experiments.suites import seed_list as parse_seeds
from alice_il.experiments.validate import check_suite, report_dir
from alice_il.utils import atomic_write_text, data_dir, stable_hash

#: Cells (x seeds) from which ``bench`` says what it is doing before the first job (building, checks, keys).
BIG_SUITE = 1_000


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
    seeds_per_job: int | None = None,
    report_only: bool = False,
    reuse_stale: bool = False,
    backend: str = "local",
    address: str | None = None,
    retry_failed: bool = False,
    cell_timeout: float | None = None,
    only_algos: list[str] | None = None,
    start_by: float | None = None,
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
    the batching. ``seeds_per_job`` K splits each cell's missing seeds into jobs of at most K
    (default: one job per cell, and one job per seed for an algorithm whose members train one
    after another, ``Spec.batched`` False), so a cluster's wall time is not bounded by its longest
    cell; a seed's row is the same however its cell's seeds are split. A job being computed by another live ``bench`` process (a claim in the store)
    is not computed again: this run waits for its rows.
    ``report_only`` writes the report from the rows already stored and runs nothing; the report
    then lists the cells still missing.
    ``seeds`` replaces the suite's seeds: a count ``n`` (seeds ``seed_start`` .. ``seed_start + n - 1``)
    or an explicit list; ``seed_start`` alone keeps the suite's count from a new first seed (a
    confirmation block, e.g. 1000).
    A job that fails (its algorithm raises or returns something unusable, its worker process dies
    ``backends.MAX_RETRIES`` + 1 times, or it runs longer than ``cell_timeout`` seconds — default
    the suite's ``cell_timeout``, 0 for no limit) is recorded in the store's ``failures`` with its
    one-line error; the other jobs go on, the report is written from the rows there are and lists
    the failed jobs, and ``SuiteFailed`` is raised at the end. A later run re-runs failed jobs like
    any missing row; ``retry_failed`` re-runs only the jobs recorded as failed.
    ``scaling`` is not a grid of cells but the exact toy-MDP experiment (``alice_il.science.scaling``).
    ``only_algos`` (``--algo``, joining the benchmark) computes only those algorithms' cells and
    reports them beside the suite's shipped reference rows (``join_cells``, ``experiments.shipped``).
    ``start_by`` (minutes, local backend) starts no job after that many minutes from the call: the
    jobs running then finish and are stored, the report lists the cells still missing, and
    ``SuiteStopped`` is raised at the end (a run of limited length, e.g. one session's share of a
    long suite, then loses no started job).
    """
    called = time.monotonic()
    check_backend(backend, address)
    check_start_by(backend, start_by)
    if start_by is not None:
        check_range("--start-by", start_by, 0, None, lo_open=True,
                    fix="the minutes after which no job starts, e.g. 100 for a 140-minute session")
    # a bad or unreachable cluster address fails here, before any work
    remote = backend == "ray" and not report_only and cluster_address(address) is not None
    if name == SCALING:
        from alice_il.science.scaling import run_scaling

        return run_scaling(Path(out) if out else data_dir() / "reports" / "scaling", progress=progress)
    def announce(n: int) -> None:  # a large grid takes a while to build and check: say what is happening
        if progress and n >= BIG_SUITE:
            print(f"suite {name}: {n} cells; building and checking them", file=sys.stderr, flush=True)

    suite = load_suite(name, overrides=overrides, on_cells=announce)
    seed_list = suite_seeds(suite.seeds, seeds, seed_start)
    computed: set[int] | None = None  # ids of the cells this run may compute (None: every cell)
    if only_algos:
        if report_only or retry_failed:
            raise ConfigError("--algo computes the named algorithms' cells: give it without --report-only/--retry-failed")
        cells, joining = join_cells(suite.cells, only_algos)
        suite, computed = replace(suite, cells=cells), {id(c) for c in joining}
    if retry_failed and report_only:
        raise ConfigError("--retry-failed runs the failed jobs and --report-only runs nothing: give one of them")
    timeout = _timeout(suite.cell_timeout, cell_timeout, backend)
    per_job = _per_job(seeds_per_job, batch_seeds)
    big = progress and len(suite.cells) * len(seed_list) >= BIG_SUITE
    check_suite(suite, seed_list, store, workers, write=not report_only, plugins=not report_only)  # before any runs
    out_dir = report_dir(suite.name, out)
    out_dir.mkdir(parents=True, exist_ok=True)
    store = store or Store()
    if only_algos:
        _import_shipped(store, suite.name, reuse_stale)
    t0 = time.perf_counter()
    # the runner imports the learner (torch): only after every argument check
    from alice_il.experiments.runner import cell_keys

    plan = [_Cell(c, cell_keys(c, seed_list))
            for c in tqdm(suite.cells, desc=f"suite {suite.name}: row keys", disable=None if big else True, leave=False)]
    for pc in plan:
        pc.lookup(store, reuse_stale, by_config=report_only)
        if not report_only:  # a stored row of another suite (or of `run`) now belongs to this one too
            store.add_member([pc.keys[s] for s, r in pc.rows.items() if not r.get("stale")], suite.name)
    if report_only:
        if not any(pc.rows for pc in plan):  # an empty report would replace a real one in out_dir
            raise ConfigError(f"--report-only: no stored rows of suite {suite.name!r} for this code in {store.path}; "
                              f"run `alice-il bench {suite.name}` first (or add --reuse-stale for rows of other code)")
        recorded = store.failures(suite.name)
        lines = {recorded[k] for pc in plan for s, k in pc.keys.items() if k in recorded and s not in pc.rows}
        return _write_report(suite, plan, out_dir, partial="written with `--report-only`", failed=[CellFailed(*f) for f in sorted(lines)])
    # workers of a remote cluster cannot write into this machine's folders: only local jobs log
    log_root = None if remote else str(out_dir / "logs")
    failed_before = set(store.failures(suite.name)) if retry_failed else None
    if failed_before is not None and not any(pc.keys[s] in failed_before for pc in plan for s in pc.missing()):
        tqdm.write(f"--retry-failed: no failed jobs of suite {suite.name} are recorded in {store.path}; "
                   "nothing to re-run", file=sys.stderr)
    jobs = [Job(pc.cfg, tuple(group), _cached_refs(store, pc.cfg), log_root)
            for pc in plan if computed is None or id(pc.cfg) in computed
            for group in _groups(pc.missing(failed_before), _job_size(pc.cfg, per_job))]
    if computed is not None:
        n_rows = sum(len(j.seeds) for j in jobs)
        tqdm.write(f"suite {suite.name}: computing {n_rows} rows in {len(computed)} cells ({', '.join(dict.fromkeys(only_algos or []))}); "
                   f"the other {len(plan) - len(computed)} cells come from the stored rows", file=sys.stderr)
    n_workers = default_workers() if workers is None else max(1, int(workers))
    bar = tqdm(total=len(jobs), desc=f"suite {suite.name} ({sum(len(j.seeds) for j in jobs)} rows to run, "
               f"{backend} backend, {min(n_workers, max(1, len(jobs)))} workers)", disable=None if progress else True)
    by_cell = {id(pc.cfg): pc for pc in plan}
    mine, theirs = _claim(store, jobs, by_cell)
    stop_heartbeat = _start_heartbeat(store.path, [by_cell[id(j.cell)].job_id(j.seeds) for j in mine])
    failed: list[CellFailed] = []

    def on_done(i: int, rows: list[dict[str, Any]]) -> None:
        _store_rows(store, mine[i], by_cell[id(mine[i].cell)], rows, suite.name)
        bar.set_postfix_str(f"done {mine[i].cell.env} {mine[i].cell.preset or ''} {mine[i].cell.algo}")
        bar.update(1)

    def on_failed(i: int, error: CellFailed) -> None:
        _store_failure(store, mine[i], by_cell[id(mine[i].cell)], error, suite.name)
        failed.append(error)
        if progress:
            bar.write(f"failed: {error.line}", file=sys.stderr)
        bar.update(1)

    deadline = None if start_by is None else called + 60 * start_by
    try:
        not_started = run_jobs(mine, on_done, backend=backend, workers=n_workers, address=address,
                               on_failed=on_failed, timeout=timeout, start_by=deadline)
    finally:
        stop_heartbeat()
        store.release([by_cell[id(j.cell)].job_id(j.seeds) for j in mine])
    failed += _await_others(store, theirs, by_cell, suite.name, bar)
    bar.close()
    out_dir = _write_report(suite, plan, out_dir, wall_s=time.perf_counter() - t0, failed=failed,
                            partial=f"no job started after --start-by {start_by:g} minutes" if not_started else None)
    if failed:
        raise SuiteFailed(suite.name, out_dir, [f.line for f in failed], len(jobs))
    if not_started:
        raise SuiteStopped(suite.name, out_dir, not_started, len(jobs), start_by or 0.0)
    return out_dir


def join_cells(cells: list[RunConfig], algos: list[str]) -> tuple[list[RunConfig], list[RunConfig]]:
    """The suite's cells plus the cells of ``algos``, and those cells alone. An algorithm the suite
    runs gets its own cells; any other (a plug-in) runs at its defaults on every setting where the
    suite runs ``bc`` (the baseline of every comparison; every setting if the suite has no BC)."""
    from alice_il.algorithms import api
    from alice_il.experiments.runner import config_key

    mine: list[RunConfig] = []
    for algo in dict.fromkeys(algos):
        api.resolve(algo)  # an unknown name or a broken plug-in fails here, before any work
        own = [c for c in cells if c.algo == algo]
        base = [c for c in cells if c.algo == "bc"] or cells
        new = {config_key(to_dict(replace(c, algo=algo, params={}))): replace(c, algo=algo, params={}) for c in base}
        mine += own or list(new.values())
    known = {id(c) for c in cells}
    return cells + [c for c in mine if id(c) not in known], mine


def _import_shipped(store: Store, suite: str, reuse_stale: bool) -> None:
    """Add the suite's shipped reference rows to ``store`` (verified; stored rows are kept) and say
    which of them the installed code would not reproduce."""
    from alice_il.experiments import shipped
    from alice_il.experiments.runner import cell_label
    from alice_il.experiments.store import import_rows

    entries = shipped.entries(suite)
    if not entries:
        raise ConfigError(f"--algo: no shipped reference rows of suite {suite!r} in {shipped.folder()} (a source "
                          "checkout has them in results/; or set $ALICE_IL_RESULTS); without --algo, "
                          f"`alice-il bench {suite}` computes every row")
    new = import_rows(store, entries)
    old = shipped.stale(entries)
    # said even with --quiet: which rows the comparison rests on
    tqdm.write(f"suite {suite}: {len(entries)} shipped reference rows ({new} new to {store.path})", file=sys.stderr)
    if old:
        cells = sorted({cell_label(from_dict(RunConfig, e[1]["config"])) for e in old})
        how = ("compared as stale rows (marked in the report)" if reuse_stale else
               "not compared (add --reuse-stale to compare against them, marked stale)")
        tqdm.write(f"suite {suite}: {len(old)} shipped rows were made by other code or another expert and are {how}; "
                   f"`alice-il bench {suite}` recomputes them: {'; '.join(cells[:5])}"
                   + (f"; … ({len(cells)} cells)" if len(cells) > 5 else ""), file=sys.stderr)


def _timeout(in_suite: float | None, flag: float | None, backend: str) -> float | None:
    """The per-job wall-time limit: ``--cell-timeout`` if given (0: none), else the suite's."""
    if flag is not None:
        check_range("--cell-timeout", flag, 0, MAX_CELL_TIMEOUT, fix="seconds per job; 0 for no limit")
    timeout = (in_suite if flag is None else flag) or None
    if timeout and backend != "local":
        raise ConfigError(f"cell_timeout = {timeout:g} s applies to the local backend; for --backend {backend} "
                          "pass --cell-timeout 0 (no limit)")
    return timeout


class SuiteFailed(Exception):
    """Some jobs of a suite failed; the other jobs' rows are stored and the report is written.
    ``out``: the report folder; ``errors``: one line per failed job."""

    def __init__(self, suite: str, out: Path, errors: list[str], jobs: int) -> None:
        super().__init__(suite, out, errors, jobs)
        self.suite, self.out, self.errors, self.jobs = suite, out, errors, jobs

    def __str__(self) -> str:
        return (f"suite {self.suite}: {len(self.errors)} of {self.jobs} jobs failed (the others' rows are stored; "
                f"`alice-il bench {self.suite} --retry-failed` re-runs the failed ones): " + "; ".join(self.errors))


class SuiteStopped(Exception):
    """``start_by`` passed before every job started; the finished jobs' rows are stored and the
    report (listing the missing cells) is written. ``out``: the report folder."""

    def __init__(self, suite: str, out: Path, not_started: int, jobs: int, minutes: float) -> None:
        super().__init__(suite, out, not_started, jobs, minutes)
        self.suite, self.out, self.not_started, self.jobs, self.minutes = suite, out, not_started, jobs, minutes

    def __str__(self) -> str:
        return (f"suite {self.suite}: {self.not_started} of {self.jobs} jobs not started (--start-by {self.minutes:g} "
                f"minutes passed); the finished jobs' rows are stored, and `alice-il bench {self.suite}` computes the rest")


def _store_rows(store: Store, job: Job, pc: _Cell, rows: list[dict[str, Any]], suite: str) -> None:
    """A finished job's rows into the store (one transaction; clears the keys' failures) and the plan."""
    from alice_il.experiments.runner import config_key, refs_key

    store.put_many([(pc.keys[r["seed"]], config_key(r["config"]), r["config"], r) for r in rows], suite)
    store.release([pc.job_id(job.seeds)])
    if rows:
        store.put_ref(refs_key(job.cell, rows[0].get("expert_digest")),
                      [rows[0]["expert_return_mean"], rows[0]["random_return_mean"]])
    for r in rows:
        pc.rows[r["seed"]] = r


def _store_failure(store: Store, job: Job, pc: _Cell, error: CellFailed, suite: str) -> None:
    from alice_il.experiments.runner import cell_label

    store.put_failure([pc.keys[s] for s in job.seeds], suite, pc.job_id(job.seeds), cell_label(job.cell), error.line,
                      error.detail)
    store.release([pc.job_id(job.seeds)])


@dataclass
class _Cell:
    """A suite cell's row keys and, per seed, its stored (or stale, or newly computed) row."""

    cfg: RunConfig
    keys: dict[int, str]
    rows: dict[int, dict[str, Any]] = field(default_factory=dict)

    def lookup(self, store: Store, reuse_stale: bool, by_config: bool = False) -> None:
        """The stored row of each seed by its key; with ``by_config`` (``--report-only``), for a
        plug-in that is not importable here (so its source digest, part of the key, is unknown),
        the newest row of the seed's config that this code made (``unchecked_plugin``)."""
        from alice_il.experiments.runner import _expert_digest_of, config_key, plugin_digests

        unknown = by_config and ":" in self.cfg.algo and plugin_digests(self.cfg).get("algo") is None
        for s, k in self.keys.items():
            row = store.get(k)
            if row is None and unknown:
                old = store.latest_for_config(config_key(to_dict(replace(self.cfg, seed=s))))
                if old is not None and (old.get("code_digest"), old.get("expert_digest")) == (
                        code_digest(self.cfg.algo), _expert_digest_of(self.cfg.expert, self.cfg.env)):
                    row = {**old, "unchecked_plugin": True}
            if row is None and reuse_stale:
                old = store.latest_for_config(config_key(to_dict(replace(self.cfg, seed=s))))
                row = None if old is None else {**old, "stale": True}
            if row is not None:
                self.rows[s] = row

    def missing(self, among: set[str] | None = None) -> list[int]:
        """Seeds without a row (only those whose key is in ``among``, if given)."""
        return [s for s, k in self.keys.items() if s not in self.rows and (among is None or k in among)]

    def job_id(self, seeds: tuple[int, ...]) -> str:
        return stable_hash(sorted(self.keys[s] for s in seeds), n=20)


def _per_job(seeds_per_job: int | None, batch_seeds: bool) -> int | None:
    """Seeds per job: ``--seeds-per-job`` (checked), 1 without batching, None for a cell's all."""
    if seeds_per_job is None:
        return None if batch_seeds else 1
    check_range("--seeds-per-job", seeds_per_job, 1, None, integer=True, fix="the seeds one job trains together")
    if not batch_seeds:
        raise ConfigError("--seeds-per-job splits a cell's seeds into batched jobs and --no-batch-seeds runs each "
                          "seed alone: give one of them")
    return seeds_per_job


def _job_size(cell: RunConfig, per_job: int | None) -> int | None:
    """Seeds per job of ``cell``: ``per_job`` (the flags') if set, else one for an algorithm whose
    members train one after another (``Spec.batched`` False: its seeds then run in parallel jobs)
    and None (the cell's all, one batched model) for any other."""
    from alice_il.algorithms import api

    if per_job is not None:
        return per_job
    return None if api.resolve(cell.algo).batched else 1


def _groups(seeds: list[int], per_job: int | None) -> list[list[int]]:
    """A cell's seeds as jobs of ``per_job`` seeds (the last may be shorter); None: one job."""
    k = per_job or max(1, len(seeds))
    return [seeds[i:i + k] for i in range(0, len(seeds), k)]


def _cached_refs(store: Store, cfg: RunConfig) -> tuple[float, float] | None:
    from alice_il.experiments.runner import _expert_digest_of, refs_key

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
                  poll: float = 2.0) -> list[CellFailed]:
    """Wait for the jobs another bench process claimed; compute any whose claimant died (in this
    process). Returns the failures of those that failed here."""
    pending = list(theirs)
    failed: list[CellFailed] = []
    while pending:
        still = []
        for job in pending:
            pc = by_cell[id(job.cell)]
            got = {s: store.get(pc.keys[s]) for s in job.seeds}
            if all(got.values()):
                store.add_member([pc.keys[s] for s in job.seeds], suite)
                pc.rows.update({s: r for s, r in got.items() if r})
            elif store.claimed_by_other(pc.job_id(job.seeds)) or not store.claim(pc.job_id(job.seeds)):
                still.append(job)
                continue
            else:  # its claimant died before finishing: compute it here
                rows = compute(job)
                error = failure_of(rows)
                if error is None:
                    _store_rows(store, job, pc, rows, suite)
                else:
                    _store_failure(store, job, pc, error, suite)
                    failed.append(error)
            bar.update(1)
        pending = still
        if pending:
            time.sleep(poll)
    return failed


def _write_report(suite: Any, plan: list[_Cell], out_dir: Path, *, partial: str | None = None,
                  wall_s: float | None = None, failed: list[CellFailed] | None = None) -> Path:
    from alice_il.experiments.report import markdown, plot, write_csv
    from alice_il.experiments.runner import cell_label

    rows = [pc.rows[s] for pc in plan for s in pc.keys if s in pc.rows]
    missing = [f"- {cell_label(pc.cfg)}: {len(pc.rows)}/{len(pc.keys)} seeds" for pc in plan
               if len(pc.rows) < len(pc.keys)]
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
        desc += f"\n\n**Partial report** ({partial}): cells not yet run or incomplete:\n\n" + "\n".join(missing)
    if failed:
        desc += (f"\n\n**{len(failed)} jobs failed**, so their rows are missing (`alice-il bench {suite.name} "
                 "--retry-failed` re-runs them; tracebacks in `failures.txt`):\n\n"
                 + "\n".join(f"- {f.line}" for f in failed))
        atomic_write_text(out_dir / "failures.txt", "".join(f"{f.line}\n\n{f.detail or '(no traceback)'}\n\n"
                                                            for f in failed))
    else:
        (out_dir / "failures.txt").unlink(missing_ok=True)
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
