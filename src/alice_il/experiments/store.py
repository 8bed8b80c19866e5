"""Results store: one SQLite database under the data folder; a row per (cell, seed, code, expert).

Schema 2 (``meta.schema = 2``):

* ``results``: one row per key. The key hashes the run config (seed included), the code digest
  and the expert's content digest (``runner.row_key``), so a row is only ever found again by
  the same config *and* the same code and expert. ``config_key`` hashes the config alone: with
  an explicit opt-in (``bench --reuse-stale``) a row of other code or another expert can be
  reused, and the report marks it. A row is written once (``INSERT OR IGNORE``): recomputing
  it never overwrites it.
* ``members``: which suites (or ``cli`` for ``alice-il run``) a row belongs to — a row shared by
  two suites keeps both labels.
* ``refs``: cached reference returns (expert, random) per env, expert digest and code.
* ``claims``: cells being computed right now by some process (``pid``, ``host``,
  ``heartbeat``), so two ``bench`` runs of one suite do not compute a cell twice.
* ``failures``: the row keys of a suite's jobs that failed (``job``, the cell's label, the
  one-line ``error``, the traceback as ``detail``, ``time``), what ``bench --retry-failed`` re-runs;
  storing a key's row clears its failures. Created when missing, so older stores of this schema
  gain it on opening.

Each write is its own transaction; a cell's seeds are committed together (``put_many``).
A store written by an older alice-il (schema 1, no provenance) is refused with the fix.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import time
from pathlib import Path
from typing import Any

from alice_il.experiments.config import ConfigError, json_ready
from alice_il.utils import data_dir

SCHEMA_VERSION = 2
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (k TEXT PRIMARY KEY, v TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS results (
    key TEXT PRIMARY KEY,
    config_key TEXT NOT NULL,
    env TEXT, algo TEXT, seed INTEGER,
    code_digest TEXT, expert_digest TEXT,
    config TEXT NOT NULL,
    row TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS results_config ON results (config_key, created);
CREATE TABLE IF NOT EXISTS members (
    key TEXT NOT NULL, suite TEXT NOT NULL, added REAL NOT NULL, PRIMARY KEY (key, suite)
);
CREATE TABLE IF NOT EXISTS refs (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS claims (
    job TEXT PRIMARY KEY, pid INTEGER NOT NULL, host TEXT NOT NULL, heartbeat REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS failures (
    key TEXT NOT NULL, suite TEXT NOT NULL, job TEXT NOT NULL, cell TEXT NOT NULL, error TEXT NOT NULL,
    detail TEXT NOT NULL, time REAL NOT NULL, PRIMARY KEY (key, suite)
);
"""
#: A claim whose heartbeat is older than this (seconds) is taken over (its process died).
CLAIM_TIMEOUT = 120.0


def default_path() -> Path:
    return data_dir() / "results.sqlite"


class Store:
    """A small wrapper over sqlite3 (see the module docstring)."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path else default_path()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(str(self.path), timeout=60)
        self._check_schema()
        self.db.executescript(SCHEMA)
        with self.db:
            self.db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))

    def _check_schema(self) -> None:
        tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "results" in tables and "meta" not in tables:
            self.db.close()
            raise ConfigError(
                f"{self.path} was written by an older alice-il (store schema 1: rows without code or expert "
                f"provenance, which cannot be trusted for this code); move it aside (mv {self.path} "
                f"{self.path.with_suffix('.v1.sqlite')}) and re-run"
            )
        if "meta" in tables:
            v = self.db.execute("SELECT v FROM meta WHERE k = 'schema'").fetchone()
            if v is not None and int(v[0]) > SCHEMA_VERSION:
                self.db.close()
                raise ConfigError(f"{self.path} has store schema {v[0]}; this alice-il reads up to "
                                  f"{SCHEMA_VERSION}: upgrade alice-il")

    # -- rows ------------------------------------------------------------------------------------

    def has(self, key: str) -> bool:
        return self.db.execute("SELECT 1 FROM results WHERE key = ?", (key,)).fetchone() is not None

    def get(self, key: str) -> dict[str, Any] | None:
        r = self.db.execute("SELECT row FROM results WHERE key = ?", (key,)).fetchone()
        return None if r is None else json.loads(r[0])

    def latest_for_config(self, config_key: str) -> dict[str, Any] | None:
        """The newest row of this config made by *any* code or expert (for ``--reuse-stale``)."""
        r = self.db.execute("SELECT row FROM results WHERE config_key = ? ORDER BY created DESC LIMIT 1",
                            (config_key,)).fetchone()
        return None if r is None else json.loads(r[0])

    def put_many(self, entries: list[tuple[str, str, dict[str, Any], dict[str, Any]]], suite: str | None) -> None:
        """Commit ``(key, config_key, config, row)`` entries in one transaction; an existing key is
        kept as it is (never overwritten) and only gains the suite label."""
        now = time.time()
        with self.db:
            for key, config_key, config, row in entries:
                self.db.execute(
                    "INSERT OR IGNORE INTO results VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (key, config_key, config.get("env"), config.get("algo"), config.get("seed"),
                     row.get("code_digest"), row.get("expert_digest"), json.dumps(json_ready(config), sort_keys=True),
                     json.dumps(json_ready(row), sort_keys=True), now),
                )
                if suite:
                    self.db.execute("INSERT OR IGNORE INTO members VALUES (?, ?, ?)", (key, suite, now))
            self.db.executemany("DELETE FROM failures WHERE key = ?", [(e[0],) for e in entries])

    def add_member(self, keys: list[str], suite: str | None) -> None:
        if not suite or not keys:
            return
        now = time.time()
        with self.db:
            self.db.executemany("INSERT OR IGNORE INTO members VALUES (?, ?, ?)", [(k, suite, now) for k in keys])

    def rows(self, suite: str | None = None) -> list[dict[str, Any]]:
        if suite is None:
            cur = self.db.execute("SELECT row FROM results ORDER BY created")
        else:
            cur = self.db.execute("SELECT r.row FROM results r JOIN members m ON m.key = r.key WHERE m.suite = ? "
                                  "ORDER BY r.created", (suite,))
        return [json.loads(r[0]) for r in cur]

    def to_dataframe(self, suite: str | None = None) -> Any:
        """The stored rows (of ``suite``, or all) flattened, one per row (``report.flatten``): the run
        config's fields as columns (``params.KEY`` per algorithm param, ``config_id`` naming the
        configuration), then the row's metrics, provenance and per-algorithm fields (lists stay
        lists). A ``pandas.DataFrame`` if pandas is importable (it is not a dependency), else a dict
        of columns, name -> list (``None`` where a row lacks the field), which ``pandas.DataFrame``
        takes as it is."""
        from alice_il.experiments.report import columns, flatten

        cols = columns([flatten(r) for r in self.rows(suite)])
        try:
            import pandas as pd  # type: ignore[import-not-found,import-untyped,unused-ignore]
        except ImportError:
            return cols
        return pd.DataFrame(cols)

    def entries(self, suite: str | None = None) -> list[tuple[str, dict[str, Any], list[str]]]:
        """``(key, row, suites)`` of the stored rows (of ``suite``, or all), oldest first: what
        ``export_rows`` writes."""
        if suite is None:
            cur = self.db.execute("SELECT key, row FROM results ORDER BY created")
        else:
            cur = self.db.execute("SELECT r.key, r.row FROM results r JOIN members m ON m.key = r.key "
                                  "WHERE m.suite = ? ORDER BY r.created", (suite,))
        found = cur.fetchall()
        labels: dict[str, list[str]] = {}
        for k, su in self.db.execute("SELECT key, suite FROM members ORDER BY added"):  # one query, not one per row
            labels.setdefault(k, []).append(su)
        return [(k, json.loads(row), labels.get(k, [])) for k, row in found]

    def suites_of(self, key: str) -> list[str]:
        return [r[0] for r in self.db.execute("SELECT suite FROM members WHERE key = ? ORDER BY added", (key,))]

    # -- reference returns -----------------------------------------------------------------------

    def ref(self, key: str) -> Any:
        r = self.db.execute("SELECT value FROM refs WHERE key = ?", (key,)).fetchone()
        return None if r is None else json.loads(r[0])

    def put_ref(self, key: str, value: Any) -> None:
        with self.db:
            self.db.execute("INSERT OR REPLACE INTO refs VALUES (?, ?)", (key, json.dumps(json_ready(value))))

    # -- failed jobs ------------------------------------------------------------------------------

    def put_failure(self, keys: list[str], suite: str, job: str, cell: str, error: str, detail: str = "") -> None:
        """Record that the job computing ``keys`` (rows of ``suite``) failed with ``error`` (one line)."""
        now = time.time()
        with self.db:
            self.db.executemany("INSERT OR REPLACE INTO failures VALUES (?, ?, ?, ?, ?, ?, ?)",
                                [(k, suite, job, cell, error, detail, now) for k in keys])

    def failures(self, suite: str) -> dict[str, tuple[str, str]]:
        """Row key -> (error line, traceback) of each row of ``suite`` whose job failed and that has
        no row since, oldest first."""
        return {r[0]: (r[1], r[2]) for r in self.db.execute(
            "SELECT key, error, detail FROM failures WHERE suite = ? ORDER BY time", (suite,))}

    # -- claims (concurrent bench runs) -------------------------------------------------------------

    def claim(self, job: str) -> bool:
        """Claim ``job`` for this process; False if another live process holds it."""
        now, me = time.time(), (os.getpid(), socket.gethostname())
        with self.db:
            r = self.db.execute("SELECT pid, host, heartbeat FROM claims WHERE job = ?", (job,)).fetchone()
            if r is not None and (r[0], r[1]) != me and not _dead(r[0], r[1], r[2], now):
                return False
            self.db.execute("INSERT OR REPLACE INTO claims VALUES (?, ?, ?, ?)", (job, *me, now))
        return True

    def heartbeat(self, jobs: list[str]) -> None:
        if jobs:
            with self.db:
                self.db.executemany("UPDATE claims SET heartbeat = ? WHERE job = ? AND pid = ?",
                                    [(time.time(), j, os.getpid()) for j in jobs])

    def release(self, jobs: list[str]) -> None:
        if jobs:
            with self.db:
                self.db.executemany("DELETE FROM claims WHERE job = ? AND pid = ?", [(j, os.getpid()) for j in jobs])

    def claimed_by_other(self, job: str) -> bool:
        r = self.db.execute("SELECT pid, host, heartbeat FROM claims WHERE job = ?", (job,)).fetchone()
        if r is None or (r[0], r[1]) == (os.getpid(), socket.gethostname()):
            return False
        return not _dead(r[0], r[1], r[2], time.time())

    def close(self) -> None:
        self.db.close()


def _dead(pid: int, host: str, heartbeat: float, now: float) -> bool:
    if now - heartbeat > CLAIM_TIMEOUT:
        return True
    if host != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


# -- moving rows between stores ------------------------------------------------------------------


def export_rows(entries: list[tuple[str, dict[str, Any], list[str]]], path: str | Path) -> int:
    """Write rows as JSON Lines (``{"key", "suites", "row"}`` per line), atomically; returns the
    count. The file is plain JSON: importing it runs no code."""
    from alice_il.utils import atomic_write_text

    lines = [json.dumps({"key": k, "suites": suites, "row": json_ready(row)}, sort_keys=True)
             for k, row, suites in entries]
    atomic_write_text(path, "".join(line + "\n" for line in lines))
    return len(lines)


def read_export(path: str | Path) -> list[tuple[str, dict[str, Any], list[str]]]:
    """Parse and check an ``export_rows`` file before anything is written: each line's key must be
    the key its row's config, code digest, expert digest and plug-in digests give (``runner.row_key``),
    so an imported row is found only by the config, code and expert that made it."""
    from alice_il.experiments.runner import row_key

    out = []
    for i, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
            key, row, suites = e["key"], e["row"], list(e.get("suites", []))
            want = row_key(row["config"], row["code_digest"], row.get("expert_digest"), row.get("plugins"))
        except (ValueError, KeyError, TypeError) as err:
            raise ConfigError(f"{path}:{i}: not a row of `alice-il results --export` ({type(err).__name__}: {err}); "
                              f"re-export it with `alice-il results --export FILE`") from None
        if key != want:
            raise ConfigError(f"{path}:{i}: key {key} does not match its row (config, code_digest and expert_digest "
                              f"give {want}): the row was edited or made by another alice-il; re-export it")
        out.append((key, row, suites))
    return out


def import_rows(store: Store, entries: list[tuple[str, dict[str, Any], list[str]]]) -> int:
    """Add checked ``read_export`` entries to ``store`` (existing keys are kept and only gain their
    suite labels); returns how many rows were new."""
    from alice_il.experiments.runner import config_key

    new = sum(not store.has(k) for k, _, _ in entries)
    store.put_many([(k, config_key(row["config"]), row["config"], row) for k, row, _ in entries], None)
    for suite in sorted({su for _, _, suites in entries for su in suites}):
        store.add_member([k for k, _, suites in entries if suite in suites], suite)
    return new
