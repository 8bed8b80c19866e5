"""Small shared helpers: the data folder and the paths under it, atomic file writes, regular files,
bounded JSON, stable hashes, exceptions as one line."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import sysconfig
import tempfile
import threading
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from alice_il.types import ConfigError

#: Deepest nesting ``load_json`` accepts: rows, cards and metadata nest a few levels; a file nested
#: deeper is hostile or corrupt (and would exhaust Python's recursion limit further on).
MAX_JSON_DEPTH = 64


def data_root() -> Path:
    """The data folder, ``$ALICE_IL_DATA`` or ``./data``, with symlinks resolved; not created (a
    read needs nothing on disk). A symlink loop is a ``ConfigError``."""
    raw = os.environ.get("ALICE_IL_DATA") or "data"
    try:
        d = Path(raw).resolve()
    except (RuntimeError, OSError) as e:  # Python 3.11/3.12 raise on a loop
        raise _loop(raw, e) from None
    if d.is_symlink():  # newer Pythons return a looping path unresolved
        raise _loop(raw, "the link never reaches a folder")
    return d


def _loop(raw: str, why: object) -> ConfigError:
    return ConfigError(f"$ALICE_IL_DATA {raw} is a symlink loop ({why}); set ALICE_IL_DATA to a real folder")


def data_dir() -> Path:
    """The data folder (``data_root``), created on demand."""
    d = data_root()
    d.mkdir(parents=True, exist_ok=True)
    return d


def inside_data(path: str | os.PathLike[str]) -> Path:
    """``path``, refused (``ConfigError`` naming the symlink and its target) when it lies under the
    data folder but a symlink on the way leads out of it, or loops. Every writer of the data folder
    calls it before creating anything; a path elsewhere (an explicit ``--out``) is the caller's
    choice and passes as it is."""
    p = Path(os.path.abspath(path))
    raw = Path(os.path.abspath(os.environ.get("ALICE_IL_DATA") or "data"))
    try:
        root = data_root()
    except ConfigError:
        if p.is_relative_to(raw):
            raise
        return Path(path)
    base = next((b for b in (raw, root) if p.is_relative_to(b)), None)
    if base is None:
        return Path(path)
    cur = base
    for part in p.relative_to(base).parts:
        cur = cur / part
        if not cur.is_symlink():
            continue
        try:
            target = cur.resolve()
        except (RuntimeError, OSError) as e:
            raise ConfigError(f"{cur} (under the data folder {root}) is a symlink loop ({e}); "
                              "replace it with a folder or file") from None
        if target.is_symlink() or not target.is_relative_to(root):
            raise ConfigError(
                f"{cur} is a symlink to {os.readlink(cur)}, outside the data folder {root}; alice-il writes only "
                f"inside its data folder: replace the symlink with a folder, or set ALICE_IL_DATA to a folder that holds it"
            )
    return Path(path)


def make_dir(path: str | os.PathLike[str]) -> Path:
    """``mkdir -p path`` after ``inside_data``: never creates a folder outside the data folder."""
    p = inside_data(path)
    p.mkdir(parents=True, exist_ok=True)
    return p


def regular_file(path: str | os.PathLike[str], what: str, error: type[Exception] = ConfigError) -> Path:
    """``path``, refused with ``error`` when it exists but is a FIFO, socket or device: opening one
    by name would block or read a stream. A missing path or a directory is left to the caller's own
    message. Called before any file named by a user or a data file is opened."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        return p
    except OSError as e:
        raise error(f"{what} {p} cannot be read ({e.strerror or e}); check the path") from None
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a special file")
        raise error(f"{what} {p} is {kind}, not a regular file; pass a regular file")
    return p


def load_json(text: str | bytes, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads`` that raises only ``ValueError``: for text that is not JSON (or not UTF-8), and
    for nesting deeper than ``max_depth`` levels (which ``json.loads`` would meet as a
    ``RecursionError``)."""
    try:
        obj = json.loads(text)
    except RecursionError:
        raise ValueError(f"JSON nested deeper than {max_depth} levels") from None
    stack = [(obj, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, dict | list):
            if d > max_depth:
                raise ValueError(f"JSON nested deeper than {max_depth} levels")
            stack.extend((v, d + 1) for v in (x.values() if isinstance(x, dict) else x))
    return obj


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it over ``path``.

    A killed process leaves at most a ``.tmp`` file behind, never a half-written ``path``. A path
    under the data folder is checked with ``inside_data`` first.
    """
    path = Path(path)
    make_dir(inside_data(path).parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp creates 0600; results and data are meant to be shared
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def stable_hash(obj: Any, n: int = 12) -> str:
    """Hex digest of a JSON-serialisable object, independent of dict order."""
    blob = json.dumps(obj, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:n]


def one_line(e: BaseException) -> str:
    """``e``'s message on one line (its type name when it has none)."""
    return " ".join(str(e).split()) or type(e).__name__


def describe_exception(e: BaseException) -> str:
    """``e`` as one line: its type and message, or ``called sys.exit(CODE)`` for a ``SystemExit``,
    and where it was raised — the innermost frame outside the standard library and installed
    packages (the plug-in's own line, not NumPy's), e.g. ``RuntimeError: boom (at plug.py:12)``."""
    if isinstance(e, SystemExit):
        what = f"called sys.exit({e.code!r})"
    else:
        msg = " ".join(str(e).split())
        what = f"{type(e).__name__}: {msg}" if msg else type(e).__name__
    frames = traceback.extract_tb(e.__traceback__)
    lib = tuple(p for p in {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")} if p)
    own = [f for f in frames if not f.filename.startswith(lib)] or frames
    return f"{what} (at {Path(own[-1].filename).name}:{own[-1].lineno})" if own else what


def format_exception(e: BaseException) -> str:
    """``e``'s full traceback (with its causes) as text."""
    return "".join(traceback.format_exception(e))


#: Set when this process receives SIGINT (Ctrl-C) while the CLI runs: tells a real interrupt apart
#: from a ``KeyboardInterrupt`` raised by code (a plug-in), which is that code's failure.
def set_torch_threads() -> None:
    """Torch's intra-op threads for work in this process: ``$ALICE_IL_THREADS`` (checked by
    ``validate.check_env_vars``), default 1, as in every worker process. Called by each CLI command
    that computes, once its input has passed its checks (importing torch takes seconds, and a
    refusal never imports it), and by the local backend before a job it runs in this process."""
    import torch

    torch.set_num_threads(int(os.environ.get("ALICE_IL_THREADS") or 1))


INTERRUPTED = threading.Event()


def interrupted_by_signal() -> bool:
    return INTERRUPTED.is_set()
