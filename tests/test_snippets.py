"""Every code block of the README and the docs runs as written.

* ``python`` blocks run in order, one subprocess per page (its working folder and ``ALICE_IL_DATA``
  a fresh temporary folder), each block in a fresh namespace: a reader can copy any one of them
  alone. A block whose first line
  is ``# name.py`` is a file: it is written to the working folder and imported, as a reader would
  save it (the page's shell commands then find it on ``PYTHONPATH=.``). Each block may use
  ``BLOCK_SECONDS`` of CPU time (measured in the child, so a loaded machine does not fail it: a
  guard against an example that trains for minutes — shrink its budget and say the full one in the
  text, e.g. ``FitConfig(steps=2_000)  # the paper's is 100_000``); ``HANG_SECONDS`` of wall time
  per block only catch a hang.
* ``bash`` / ``sh`` / ``console`` blocks: every ``alice-il`` command is parsed by the CLI's own
  parser; the cheap ones (``CHEAP``: listings, ``--help``) run, and the algorithms ``run`` and
  ``algos`` name (plug-ins too, on the ``PYTHONPATH=`` the line gives) resolve. Other commands
  (``make``, ``pip``) are not checked.
* A block that cannot run here (it needs a file only the reader has, or trains for minutes) is
  marked ``<!-- snippet: no-run (the reason) -->`` right before it; at most ``MAX_NO_RUN`` are.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from alice_il import cli, published

ROOT = Path(__file__).resolve().parents[1]
BLOCK_SECONDS = 30
HANG_SECONDS = 600
MAX_NO_RUN = 3
SHELL = ("bash", "sh", "console", "shell")
#: Commands that run (listings and help); every other ``alice-il`` command is only parsed (and
#: ``algos`` / ``run`` resolve the algorithms they name, and ``algos`` describes them).
CHEAP = (("expert", "list"), ("bench", "--list"))
FENCE = re.compile(r"^(\s*)```(\S*)\s*$")
MARK = re.compile(r"^\s*<!-- snippet: (\S+?)(?: \((.+)\))? -->\s*$")


@dataclass(frozen=True)
class Block:
    page: str
    line: int
    lang: str
    code: str
    mark: str = ""
    reason: str = ""


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of ``page`` (dedented), each with the snippet mark right before it."""
    lines, out, i = page.read_text().splitlines(), [], 0
    name = str(page.relative_to(ROOT))
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m or not m.group(2):
            i += 1
            continue
        indent, start = len(m.group(1)), i
        i += 1
        body = []
        while i < len(lines) and not FENCE.match(lines[i]):
            body.append(lines[i][indent:])
            i += 1
        prev = next((s for s in reversed(lines[:start]) if s.strip()), "")
        mark = MARK.match(prev)
        out.append(Block(name, start + 1, m.group(2), "\n".join(body) + "\n",
                         mark.group(1) if mark else "", (mark.group(2) or "") if mark else ""))
        i += 1
    return out


PAGES = [p for p in published.pages(ROOT) if any(b.lang in ("python", *SHELL) for b in blocks(p))]
ALL = [b for p in published.pages(ROOT) for b in blocks(p)]

RUNNER = r"""
import importlib, json, sys, time, traceback
sys.path.insert(0, ".")
for b in json.load(open(sys.argv[1])):
    ns = {"__name__": "__snippet__"}
    first = b["code"].lstrip().splitlines()[0] if b["code"].strip() else ""
    t = time.process_time()
    try:
        if first.startswith("# ") and first.endswith(".py") and " " not in first[2:]:
            open(first[2:], "w").write(b["code"])
            importlib.import_module(first[2:-3])
        else:
            exec(compile(b["code"], f"{b['page']}:{b['line']}", "exec"), ns)
    except BaseException:
        print(f"SNIPPET FAILED {b['page']}:{b['line']}\n" + traceback.format_exc(), file=sys.stderr)
        sys.exit(1)
    print(json.dumps({"line": b["line"], "cpu_s": round(time.process_time() - t, 2)}), flush=True)
"""


def _env(tmp: Path) -> dict[str, str]:
    env = {**os.environ, "ALICE_IL_DATA": str(tmp / "data"), "MINARI_DATASETS_PATH": str(tmp / "minari"),
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]), "MPLBACKEND": "Agg"}
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    return env


def commands(code: str) -> list[tuple[list[str], dict[str, str]]]:
    """The ``alice-il`` commands of a shell block, as argv lists with their ``VAR=value``
    prefixes (``$ `` prompts, trailing comments and ``\\`` continuations handled)."""
    out = []
    for line in code.replace("\\\n", " ").splitlines():
        words = shlex.split(line.strip().removeprefix("$ "), comments=True)
        env = {}
        while words and re.match(r"^[A-Z_][A-Z0-9_]*=", words[0]):
            k, v = words.pop(0).split("=", 1)
            env[k] = v
        if words and words[0] == "alice-il":
            out.append((words[1:], env))
    return out


def _check_command(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    cheap = "--help" in argv or "--version" in argv or any(tuple(argv[: len(c)]) == c for c in CHEAP)
    if cheap:
        code = cli.main(argv)
        err = capsys.readouterr().err
        assert code == 0, f"`alice-il {shlex.join(argv)}` exited {code}: {err.strip()[:300]}"
        return
    try:
        a = cli._parser().parse_args(argv)
    except SystemExit:
        raise AssertionError(f"`alice-il {shlex.join(argv)}` does not parse: {capsys.readouterr().err.strip()}") from None
    from alice_il.algorithms import api

    if a.cmd == "run":
        api.resolve(a.algo)  # a plug-in named by the page (a file block) imports and is an algorithm
    if a.cmd == "algos":  # the listing without its code digests (those hash the package per algorithm)
        assert all(api.describe(api.resolve(n)) for n in a.names or list(api.REGISTRY))


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_code_block_of_the_page_runs(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]):
    page_blocks = [b for b in blocks(page) if b.mark != "no-run"]
    python = [b.__dict__ for b in page_blocks if b.lang == "python"]
    if python:
        (tmp_path / "blocks.json").write_text(json.dumps(python))
        try:
            proc = subprocess.run([sys.executable, "-c", RUNNER, str(tmp_path / "blocks.json")], cwd=tmp_path,
                                  env=_env(tmp_path), capture_output=True, text=True,
                                  timeout=HANG_SECONDS * len(python))
        except subprocess.TimeoutExpired as e:
            done = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
            raise AssertionError(f"{page.name}: its python blocks hung (over {HANG_SECONDS} s each; done: {done!r})") from None
        assert proc.returncode == 0, proc.stderr[-3000:]
        for line in proc.stdout.splitlines():
            if line.startswith('{"line"'):
                b = json.loads(line)
                assert b["cpu_s"] <= BLOCK_SECONDS, (f"{page.name}:{b['line']}: the block used {b['cpu_s']} s of CPU "
                                                     f"(over {BLOCK_SECONDS}); shrink its budget")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    for b in page_blocks:
        if b.lang in SHELL:
            for argv, env in commands(b.code):
                with monkeypatch.context() as m:
                    for folder in env.get("PYTHONPATH", "").split(os.pathsep) if env.get("PYTHONPATH") else ():
                        m.syspath_prepend(str(ROOT / folder if (ROOT / folder).is_dir() and folder != "." else tmp_path / folder))
                    _check_command(argv, capsys)


def test_blocks_that_do_not_run_are_few_and_say_why():
    marks = [b for b in ALL if b.mark]
    assert all(b.mark == "no-run" and b.reason for b in marks), [f"{b.page}:{b.line} {b.mark}" for b in marks]
    assert len(marks) <= MAX_NO_RUN, [f"{b.page}:{b.line} ({b.reason})" for b in marks]


def test_the_command_reader_finds_what_a_reader_would_type():
    code = "$ PYTHONPATH=. alice-il run --env CartPole-v1 \\\n  --algo bc   # one row\nmake test\nalice-il algos\n"
    assert commands(code) == [(["run", "--env", "CartPole-v1", "--algo", "bc"], {"PYTHONPATH": "."}), (["algos"], {})]
