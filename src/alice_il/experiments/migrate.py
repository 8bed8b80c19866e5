"""Carry stored rows across a pure refactor: ``alice-il results migrate``.

A row's key includes its algorithm's code digest, so any edit of the code it runs — a refactor
that changes no number included — makes every stored row stale, and ``bench`` would recompute it.
``migrate`` re-keys them instead, but only after proving the refactor changed nothing:

1. It takes the stored rows of the given suites whose code digest is not the installed code's
   (their expert and plug-in digests must be the installed ones: another expert or plug-in is not
   a refactor of this package, and those rows are left to ``bench``). A row made on another
   machine type (CPU model, architecture or BLAS core, as its ``platform`` records) is left to
   ``bench`` too: bit-identical rows are promised on one machine type only, so recomputing it here
   could not tell a refactor from the machine.
2. It groups them by cell (the config without the seed) and recomputes a stratified sample under
   the installed code: the ``per_cell`` lowest seeds of every cell in each of the suites, so every
   algorithm × preset × setting of the suites is checked, on each seed block a cell has.
3. It compares every recomputed row with its stored row field by field (``runner.same_results``:
   everything but the timing fields, the code digest and the row's content hash).
4. Only if every sampled row is identical does it write anything: the recomputed rows as the
   cell's new rows, and every other stale row of those cells as a copy under its new key with the
   installed ``code_digest``, ``migrated_from`` (the old key and code digest) and
   ``migration_verified_by`` (the keys of its cell's recomputed rows), with a new ``row_digest``.
   Old rows stay (the store never overwrites or deletes). One difference anywhere migrates
   nothing and names the cells and fields that differ.
"""

from __future__ import annotations

import dataclasses
import sys
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from alice_il.experiments.config import ConfigError, RunConfig, from_dict, to_dict
from alice_il.experiments.provenance import code_digest, platform_info
from alice_il.experiments.runner import (
    _expert_digest_of,
    cell_label,
    config_key,
    plugin_digests,
    row_key,
    run_cell,
    same_results,
)
from alice_il.experiments.store import Store, row_digest

#: Fields a migrated row may differ in from the row it re-keys (besides the timing fields).
PROVENANCE = frozenset({"code_digest", "row_digest", "migrated_from", "migration_verified_by"})

Recompute = Callable[[RunConfig, list[int]], list[dict[str, Any]]]


@dataclasses.dataclass
class Cell:
    """The stale rows of one cell (one config, several seeds) and what the migration found."""

    cfg: RunConfig
    rows: dict[int, tuple[str, dict[str, Any], list[str]]]  # seed -> (old key, row, suites)
    sample: list[int] = dataclasses.field(default_factory=list)
    recomputed: dict[int, dict[str, Any]] = dataclasses.field(default_factory=dict)
    differences: dict[int, list[str]] = dataclasses.field(default_factory=dict)

    @property
    def label(self) -> str:
        return cell_label(self.cfg, sorted(self.rows))


@dataclasses.dataclass
class Plan:
    cells: list[Cell]
    current: int  # rows keyed by the installed code, or old rows whose seed already has such a row
    skipped: list[str]  # rows left to bench (other expert, plug-in), one line each

    @property
    def stale(self) -> int:
        return sum(len(c.rows) for c in self.cells)

    @property
    def differing(self) -> list[Cell]:
        return [c for c in self.cells if c.differences]


def plan(store: Store, suites: list[str], per_cell: int = 1) -> Plan:
    """The stale rows of ``suites`` grouped by cell, each cell's sample chosen (nothing computed)."""
    if per_cell < 1:
        raise ConfigError(f"--per-cell must be >= 1, got {per_cell}")
    known = {r[0] for r in store.db.execute("SELECT DISTINCT suite FROM members")}
    for s in suites:
        if s not in known:
            raise ConfigError(f"results migrate: no stored rows belong to suite {s!r}; suites in {store.path}: "
                              f"{', '.join(sorted(known)) or 'none'}")
    cells: dict[str, Cell] = {}
    current, skipped, seen = 0, [], set()
    here = machine_type(platform_info())
    for suite in suites:
        for key, row, labels in store.entries(suite):
            if key in seen:
                continue
            seen.add(key)
            try:
                cfg = from_dict(RunConfig, row["config"], where=f"stored row {key}")
            except ConfigError as e:  # an option the installed code no longer has
                skipped.append(f"row {key}: its config does not parse under the installed code ({e})")
                continue
            if row.get("code_digest") == code_digest(cfg.algo) or store.has(_key(row, code_digest(cfg.algo),
                                                                                      plugin_digests(cfg))):
                current += 1  # current, or an old row whose seed already has a row of the installed code
                continue
            why = _not_a_refactor(cfg, row, here)
            if why:
                skipped.append(f"row {key} ({cell_label(cfg, [cfg.seed])}): {why}")
                continue
            cell = dataclasses.replace(cfg, seed=0)
            ck = config_key(to_dict(cell))
            cells.setdefault(ck, Cell(cell, {})).rows[cfg.seed] = (key, row, labels)
    for c in cells.values():
        c.sample = _sample(c, suites, per_cell)
    return Plan(list(cells.values()), current, skipped)


def _sample(c: Cell, suites: list[str], per_cell: int) -> list[int]:
    """The ``per_cell`` lowest seeds of the cell in each of ``suites`` its rows belong to: a cell two
    suites share (the same config on two seed blocks, e.g. calibration and confirmation) is checked on
    each block. Every row was found through one of ``suites``, so every cell gets a sample."""
    chosen: set[int] = set()
    for suite in suites:
        chosen.update(sorted(s for s, (_, _, labels) in c.rows.items() if suite in labels)[:per_cell])
    return sorted(chosen)


def machine_type(platform: dict[str, Any] | None) -> tuple[Any, ...]:
    """What bit-identity is promised on: the CPU model, the architecture and the BLAS core."""
    p = platform or {}
    return p.get("cpu"), p.get("machine"), p.get("blas_core")


def _not_a_refactor(cfg: RunConfig, row: dict[str, Any], here: tuple[Any, ...]) -> str:
    if ":" in cfg.algo or ":" in cfg.env or cfg.dataset:
        return "a plug-in or dataset row (bench recomputes it)"
    if row.get("expert_digest") != _expert_digest_of(cfg.expert, cfg.env):
        return "made with another expert (bench recomputes it)"
    there = machine_type(row.get("platform"))
    if there != here:
        return (f"made on another machine type ({there[0]}, {there[2]} BLAS; this one: {here[0]}, {here[2]}): "
                "migrate it on that machine type, or bench recomputes it")
    return ""


def verify(p: Plan, recompute: Recompute | None = None, log: Callable[[str], None] | None = None) -> None:
    """Recompute every cell's sample and record the fields each sampled row differs in."""
    recompute = recompute or _recompute
    for i, c in enumerate(p.cells, 1):
        if log:
            log(f"[{i}/{len(p.cells)}] {c.label}: recomputing seed(s) {', '.join(map(str, c.sample))}")
        for row in recompute(c.cfg, c.sample):
            s = int(row["seed"])
            c.recomputed[s] = row
            diff = [f for f in same_results(c.rows[s][1], row) if f not in PROVENANCE]
            if diff:
                c.differences[s] = diff


def _recompute(cfg: RunConfig, seeds: list[int]) -> list[dict[str, Any]]:
    return run_cell(cfg, seeds, store=None, progress=False)


def migrate(store: Store, p: Plan) -> int:
    """Write the verified plan (``verify`` first; refuses if any sampled row differs); returns the
    number of rows written under new keys."""
    if p.differing:
        raise ConfigError("results migrate: rows differ; nothing migrated")
    entries: dict[str | None, list[tuple[str, str, dict[str, Any], dict[str, Any]]]] = defaultdict(list)
    for c in p.cells:
        code, plugins = code_digest(c.cfg.algo), plugin_digests(c.cfg)
        verified_by = sorted(_key(row, code, plugins) for row in c.recomputed.values())
        for seed, (old_key, old, suites) in sorted(c.rows.items()):
            if seed in c.recomputed:
                row = c.recomputed[seed]
            else:
                row = {k: v for k, v in old.items() if k not in ("row_digest", "stale", "reused_from")}
                row.update(code_digest=code, migrated_from={"key": old_key, "code_digest": old.get("code_digest")},
                           migration_verified_by=verified_by)
                row["row_digest"] = row_digest(row)
            new_key = _key(row, code, plugins)
            labels: list[str | None] = list(suites) or [None]
            for suite in labels:
                entries[suite].append((new_key, config_key(row["config"]), row["config"], row))
    for suite, es in entries.items():
        store.put_many(es, suite)
    return len({e[0] for es in entries.values() for e in es})


def _key(row: dict[str, Any], code: str, plugins: dict[str, str | None]) -> str:
    return row_key(row["config"], code, row.get("expert_digest"), plugins)


def report(p: Plan) -> list[str]:
    """What ``plan`` + ``verify`` found, one line per fact (and one per differing cell)."""
    sampled = sum(len(c.recomputed) for c in p.cells)
    lines = [f"{p.stale} stale rows in {len(p.cells)} cells ({p.current} already current, {len(p.skipped)} left to "
             f"bench); recomputed {sampled} rows (at least one seed of every cell in each suite)"]
    lines += [f"  skipped: {s}" for s in p.skipped[:10]]
    for c in p.differing:
        first = ", ".join(f"seed {s}: {', '.join(f[:6])}" for s, f in sorted(c.differences.items()))
        lines.append(f"  DIFFERS {c.label}: {first}")
    if p.differing:
        lines.append(f"{len(p.differing)} of {len(p.cells)} cells differ: nothing migrated (the code change is "
                     "not a pure refactor for them; bench recomputes their rows)")
    return lines


def run(store: Store, suites: list[str], per_cell: int = 1, dry_run: bool = False) -> int:
    """The command: plan, verify, migrate (unless ``dry_run``); exit code 0, or 1 when rows differ."""
    p = plan(store, suites, per_cell)
    if not p.cells:
        print(f"nothing to migrate: {p.current} rows current, {len(p.skipped)} left to bench", file=sys.stderr)
        return 0
    verify(p, log=lambda line: print(line, file=sys.stderr))
    for line in report(p):
        print(line, file=sys.stderr)
    if p.differing:
        return 1
    if dry_run:
        print(f"--dry-run: every sampled row is bit-identical; {p.stale} rows would be migrated", file=sys.stderr)
        return 0
    n = migrate(store, p)
    print(f"migrated: every sampled row is bit-identical; {n} rows written under the installed code's keys",
          file=sys.stderr)
    return 0
