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
A read opens the database read-only (``Store(read_only=True)``: SQLite's ``mode=ro``), so it
never creates or changes a file. A file that is not an alice-il store of this schema — another
program's SQLite database, a store of an older alice-il (schema 1, no provenance), an unknown or
corrupt ``meta.schema``, missing tables — is refused in one line before anything is written, on
reads and writes alike, and left as it is. A row carries its content hash (``row_digest``),
which ``read_export`` checks on import.
"""

from __future__ import annotations

import json
import os
import re
import socket
import sqlite3
import time
from pathlib import Path
from typing import Any

from alice_il.experiments.config import ConfigError, json_ready
from alice_il.utils import data_root, inside_data, load_json, make_dir, regular_file, stable_hash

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
#: Fields every reader of a stored row relies on: (field, type, what it must be).
ROW_SHAPE = (("config", dict, "a table of settings"), ("env", str, "an env id"), ("algo", str, "an algorithm name"),
             ("seed", int, "an integer"))
#: A row's metrics: a number, or null where it is not defined (a mismatch without an expert).
METRICS = ("return_mean", "return_std", "expert_return_mean", "random_return_mean", "normalized_score", "mismatch",
           "mismatch_mse", "action_distance", "heldout_error", "expert_queries")
#: ``PRAGMA application_id`` of a store this alice-il creates ("ALIC"); 0 in older stores.
APPLICATION_ID = 0x414C4943
#: The files SQLite keeps beside a database, opened by name.
SIDE_FILES = ("-journal", "-wal", "-shm")
#: The tables every store of this schema has.
TABLES = ("meta", "results", "members", "refs", "claims")
#: A claim whose heartbeat is older than this (seconds) is taken over (its process died).
CLAIM_TIMEOUT = 120.0


def default_path() -> Path:
    """``<data>/results.sqlite`` (nothing is created: a read of a missing store is a read of no rows)."""
    return data_root() / "results.sqlite"


class Store:
    """A small wrapper over sqlite3 (see the module docstring).

    ``read_only`` opens the database with SQLite's ``mode=ro`` and ``query_only``: nothing can be
    written, and a missing file reads as an empty store without being created. Otherwise the
    path is checked to stay inside the data folder (``utils.inside_data``) and the tables are
    created in a new (empty) database. Either way a file that is not an alice-il store — another
    program's SQLite database, an unknown or corrupt ``meta.schema``, missing tables — is refused
    with a ``ConfigError`` before anything is written, and left as it is.
    """

    def __init__(self, path: str | Path | None = None, *, read_only: bool = False) -> None:
        self.path = Path(path) if path else default_path()
        self.read_only = read_only
        for f in (self.path, *(self.path.with_name(self.path.name + s) for s in SIDE_FILES)):
            regular_file(f, "results store file")  # SQLite opens its journal by name: a FIFO would block it
            if f != self.path and f.is_symlink():
                raise ConfigError(f"results store file {f} is a symbolic link (to {os.readlink(f)}); SQLite writes "
                                  "its journal there: remove the link and re-run")
        if read_only:
            self.db = self._read_only()
        else:
            make_dir(inside_data(self.path).parent)
            self.db = sqlite3.connect(str(self.path), timeout=60)
            new = self._check_schema()
            # one transaction: a new store has every table and its schema entry, or nothing
            self.db.executescript(f"BEGIN; {SCHEMA} INSERT OR IGNORE INTO meta VALUES ('schema', '{SCHEMA_VERSION}'); "
                                  f"PRAGMA application_id = {APPLICATION_ID}; COMMIT;" if new else SCHEMA)
        if read_only:
            self.db.execute("PRAGMA query_only = ON")

    def _read_only(self) -> sqlite3.Connection:
        """The store opened with ``mode=ro``; a missing or empty database reads as an empty store
        (in memory: nothing is created or written)."""
        if self.path.exists():
            self.db = sqlite3.connect(self.path.resolve().as_uri() + "?mode=ro", uri=True, timeout=60)
            if not self._check_schema():
                return self.db
            self.db.close()
        db = sqlite3.connect(":memory:")
        db.executescript(SCHEMA)
        return db

    def _check_schema(self) -> bool:
        """True for an empty database (a new store: no table, view, index or trigger, and no other
        program's ``application_id`` or ``user_version``); raises ``ConfigError`` for anything but
        an alice-il store of schema ``SCHEMA_VERSION``."""
        try:
            objects = self.db.execute("SELECT type, name FROM sqlite_master").fetchall()
            tables = {name for kind, name in objects if kind == "table"}
            app_id = self.db.execute("PRAGMA application_id").fetchone()[0]
            user_version = self.db.execute("PRAGMA user_version").fetchone()[0]
            if app_id not in (0, APPLICATION_ID):
                raise self._foreign(f"application_id {app_id:#x}, not alice-il's {APPLICATION_ID:#x}")
            if not objects:
                if user_version:
                    raise self._foreign(f"no tables, but user_version {user_version}")
                return True
            others = sorted(f"{kind} {name}" for kind, name in objects if kind in ("view", "trigger"))
            if others:
                raise self._foreign(f"it holds {', '.join(others)}")
            if "results" in tables and "meta" not in tables:
                raise self._refuse(
                    f"has a results table and no meta table: a store of an older alice-il (schema 1: rows without "
                    f"code or expert provenance, which cannot be trusted for this code) or another program's "
                    f"database; it is left untouched: move it aside (mv {self.path} "
                    f"{self.path.with_suffix('.v1.sqlite')}) and re-run")
            if "meta" not in tables:
                raise self._foreign(f"tables {', '.join(sorted(tables))}, no meta table")
            try:
                got = self.db.execute("SELECT v FROM meta WHERE k = 'schema'").fetchone()
            except sqlite3.Error as e:
                raise self._foreign(f"its meta table is not alice-il's: {e}") from None
        except sqlite3.Error:
            self.db.close()
            raise
        if got is None:
            raise self._foreign("its meta table has no schema entry")
        v = got[0]
        if not (isinstance(v, str) and re.fullmatch(r"[0-9]{1,9}", v)):
            raise self._refuse(f"has meta.schema = {v!r}, not a store schema number (this alice-il writes "
                               f"{SCHEMA_VERSION}); the file is corrupt: move it aside and re-run, or restore it from a copy")
        if int(v) > SCHEMA_VERSION:
            raise self._refuse(f"has store schema {v}; this alice-il reads up to {SCHEMA_VERSION}: upgrade alice-il")
        missing = sorted(set(TABLES) - tables)
        if int(v) != SCHEMA_VERSION or missing:
            what = f"store schema {v}" if int(v) != SCHEMA_VERSION else f"no {', '.join(missing)} table"
            raise self._refuse(f"has {what}; this alice-il reads complete stores of schema {SCHEMA_VERSION}: "
                               "move it aside and re-run")
        return False

    def _refuse(self, why: str) -> ConfigError:
        self.db.close()
        return ConfigError(f"results store {self.path} {why}")

    def _foreign(self, why: str) -> ConfigError:
        return self._refuse(
            f"is an SQLite database but not an alice-il results store ({why}); it is left untouched: "
            "set ALICE_IL_DATA to another folder, or move the file away")

    def _load(self, text: str, key: str) -> dict[str, Any]:
        """A stored row's JSON, or one ``ConfigError`` naming the row."""
        try:
            row = load_json(text)
        except ValueError as e:
            raise ConfigError(f"results store {self.path}: row {key} is corrupt ({e}); move the store aside, "
                              "or restore it from a copy or an export") from None
        bad = None if isinstance(row, dict) else f"is a {type(row).__name__}, not a row object"
        if bad is None:
            bad = next((f"has {f} = {row.get(f)!r}, not {what}" for f, tp, what in ROW_SHAPE
                        if f in row and not (isinstance(row[f], tp) and not isinstance(row[f], bool))), None)
        if bad is not None:
            raise ConfigError(f"results store {self.path}: row {key} {bad}; move the store aside, or restore it "
                              "from a copy or an export")
        return row

    # -- rows ------------------------------------------------------------------------------------

    def has(self, key: str) -> bool:
        return self.db.execute("SELECT 1 FROM results WHERE key = ?", (key,)).fetchone() is not None

    def get(self, key: str) -> dict[str, Any] | None:
        r = self.db.execute("SELECT row FROM results WHERE key = ?", (key,)).fetchone()
        return None if r is None else self._load(r[0], key)

    def latest_for_config(self, config_key: str) -> dict[str, Any] | None:
        """The newest row of this config made by *any* code or expert (for ``--reuse-stale``)."""
        r = self.db.execute("SELECT key, row FROM results WHERE config_key = ? ORDER BY created DESC LIMIT 1",
                            (config_key,)).fetchone()
        return None if r is None else self._load(r[1], r[0])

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
        return [row for _, row, _ in self.entries(suite)]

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
        return [(k, self._load(row, k), labels.get(k, [])) for k, row in found]

    def suites_of(self, key: str) -> list[str]:
        return [r[0] for r in self.db.execute("SELECT suite FROM members WHERE key = ? ORDER BY added", (key,))]

    # -- reference returns -----------------------------------------------------------------------

    def ref(self, key: str) -> Any:
        r = self.db.execute("SELECT value FROM refs WHERE key = ?", (key,)).fetchone()
        try:
            return None if r is None else load_json(r[0])
        except ValueError:
            return None  # a corrupt cached reference is measured again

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
    """Whether a claim's process is gone: its heartbeat is stale or from the future (a clock or a
    hand-made row, not a live bench), or it was this host's and that process no longer runs."""
    if not now - CLAIM_TIMEOUT <= heartbeat <= now + CLAIM_TIMEOUT:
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


def row_digest(row: dict[str, Any]) -> str:
    """A row's content hash, written into the row as ``row_digest`` when it is made
    (``runner._run_seeds``): ``stable_hash`` of the row as stored (strict JSON) without
    ``row_digest`` itself and the timing fields (``runner.is_timing``: how long the work took and
    on which machine, which differ when a row reproduces), so two rows that reproduce each other
    carry the same digest and an edit of any metric, config value, label or provenance field
    changes it. A check against edits and damage, not a signature: whoever edits a row on purpose
    can recompute it."""
    from alice_il.experiments.runner import is_timing

    skip = {"row_digest", "stale", "reused_from"}
    body = json.loads(json.dumps(json_ready({k: v for k, v in row.items() if k not in skip and not is_timing(k)})))
    return stable_hash(body, n=20)


def read_export(path: str | Path, allow_unverified: bool = False) -> list[tuple[str, dict[str, Any], list[str]]]:
    """Parse and check an ``export_rows`` file before anything is written; every problem is one
    ``ConfigError`` naming the line. Each line's key must be the key its row's config, code digest,
    expert digest and plug-in digests give (``runner.row_key``), so an imported row is found only by
    the config, code and expert that made it; its ``row_digest`` must be the hash of its fields
    (``row_digest``), so a row whose metrics were edited is refused. A row without ``row_digest``
    (made before rows carried one) is refused unless ``allow_unverified``. Random bytes, a gzip
    file, JSON nested deeper than ``utils.MAX_JSON_DEPTH`` and fields of the wrong type are refused
    the same way."""
    from alice_il.experiments.runner import row_key

    p = Path(path)
    out, unverified = [], []
    for i, line in enumerate(_export_text(p).splitlines(), 1):
        if not line.strip():
            continue
        try:
            key, row, suites = _entry(load_json(line))
            want = row_key(row["config"], row["code_digest"], row.get("expert_digest"), row.get("plugins"))
        except (ValueError, TypeError) as err:
            raise ConfigError(f"{p}:{i}: not a row of `alice-il results --export` ({type(err).__name__}: {err}); "
                              f"re-export it with `alice-il results --export FILE`") from None
        if key != want:
            raise ConfigError(f"{p}:{i}: key {key} does not match its row (config, code_digest and expert_digest "
                              f"give {want}): the row was edited or made by another alice-il; re-export it")
        _check_config(row, f"{p}:{i}: row {key}")
        if row.get("row_digest") is None:
            unverified.append(f"line {i}, row {key}")
        elif row["row_digest"] != (got := row_digest(row)):
            raise ConfigError(f"{p}:{i}: row {key}: its content hash does not match (row_digest {row['row_digest']}, "
                              f"its fields hash to {got}): a metric or another field was edited after the row was made; "
                              "re-export it from the store that made it")
        out.append((key, row, suites))
    if unverified and not allow_unverified:
        raise ConfigError(f"{p}: {len(unverified)} of {len(out)} rows carry no row_digest (first: {unverified[0]}), so "
                          "their metrics cannot be verified (rows made before alice-il hashed its rows); pass "
                          "--allow-unverified to import them as they are")
    return out


def _check_config(row: dict[str, Any], where: str) -> None:
    """A row's config is one a run of this alice-il could make (every field's type and range:
    ``RunConfig``), and the row's env, algorithm and seed are its config's; else one ``ConfigError``."""
    from alice_il.experiments.config import RunConfig, from_dict

    try:
        from_dict(RunConfig, row["config"], where="config")
    except ConfigError as e:
        raise ConfigError(f"{where}: its {e}; no run makes such a row: re-export it from the store that made it") from None
    for f in METRICS:
        v = row.get(f)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise ConfigError(f"{where}: its {f} is {v!r}, not a number; re-export it from the store that made it")
    for f in ("env", "algo", "seed"):
        if f in row and row[f] != row["config"][f]:
            raise ConfigError(f"{where}: its {f} {row[f]!r} is not its config's {row['config'][f]!r}; re-export it "
                              "from the store that made it")


def _export_text(p: Path) -> str:
    """The text of an export file, or one ``ConfigError`` (missing, not a regular file, gzip, not UTF-8)."""
    fix = "give a file written by `alice-il results --export FILE`"
    regular_file(p, "export file")
    if not p.exists() or p.is_dir():
        raise ConfigError(f"export file {p}: {'a directory' if p.exists() else 'no such file'}; {fix}")
    data = p.read_bytes()
    if data[:2] == b"\x1f\x8b":
        raise ConfigError(f"export file {p} is gzip-compressed; decompress it first (gunzip -k {p}) and import the "
                          "JSON Lines file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"export file {p} is not text (byte {e.start} is not UTF-8); {fix}") from None


def _entry(e: Any) -> tuple[str, dict[str, Any], list[str]]:
    """``(key, row, suites)`` of one export line, each field of the type ``export_rows`` writes
    (``TypeError`` naming the first that is not)."""
    def want(field: str, value: Any, *types: type) -> None:
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            names = " or ".join(_JSON_TYPES[t] for t in types)
            raise TypeError(f"{field} must be {names}, got {_JSON_TYPES.get(type(value), type(value).__name__)}")

    want("the line", e, dict)
    want("key", e.get("key"), str)
    want("row", e.get("row"), dict)
    suites, row = e.get("suites", []), e["row"]
    want("suites", suites, list)
    for su in suites:
        want("each suite label", su, str)
    want("row.config", row.get("config"), dict)
    want("row.code_digest", row.get("code_digest"), str)
    for field in ("expert_digest", "row_digest"):
        want(f"row.{field}", row.get(field), str, type(None))
    want("row.plugins", row.get("plugins"), dict, type(None))
    for field in ("env", "algo"):
        want(f"row.config.{field}", row["config"].get(field), str)
    want("row.config.seed", row["config"].get("seed"), int)
    return e["key"], row, suites


_JSON_TYPES: dict[type, str] = {dict: "an object", list: "an array", str: "a string", int: "an integer",
                                float: "a number", bool: "a boolean", type(None): "null"}


def import_rows(store: Store, entries: list[tuple[str, dict[str, Any], list[str]]]) -> int:
    """Add checked ``read_export`` entries to ``store`` (existing keys are kept and only gain their
    suite labels); returns how many rows were new."""
    from alice_il.experiments.runner import config_key

    new = sum(not store.has(k) for k, _, _ in entries)
    store.put_many([(k, config_key(row["config"]), row["config"], row) for k, row, _ in entries], None)
    for suite in sorted({su for _, _, suites in entries for su in suites}):
        store.add_member([k for k, _, suites in entries if suite in suites], suite)
    return new
