"""Small shared helpers: the data folder, atomic file writes, stable hashes, exceptions as one line."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sysconfig
import tempfile
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def data_dir() -> Path:
    """The project's data folder: ``$ALICE_IL_DATA`` or ``./data``. Created on demand."""
    d = Path(os.environ.get("ALICE_IL_DATA") or "data").resolve()
    d.mkdir(parents=True, exist_ok=True)
    return d


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it over ``path``.

    A killed process leaves at most a ``.tmp`` file behind, never a half-written ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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


def stable_hash(obj: Any, n: int = 12) -> str:
    """Hex digest of a JSON-serialisable object, independent of dict order."""
    blob = json.dumps(obj, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:n]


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
