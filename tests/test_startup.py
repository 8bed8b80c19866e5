"""Refusals that need no training import no torch (docs/reference/speed.md, "Start-up").

One subprocess runs every refusal below through ``cli.main`` in turn and reports, per refusal, its
exit code, its message and whether torch had been imported by then; the tests read that report.
Besides the fixed kinds, every registered built-in algorithm with params (``ALGORITHMS``) is
refused an unknown param and an out-of-range value of its first integer param. The seconds each
kind takes are measured by ``benchmarks/cli_startup.py``, not here.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from alice_il.algorithms import api
from alice_il.algorithms.builtin import ALGORITHMS

CART = ["run", "--env", "CartPole-v1", "--algo", "bc", "--no-store"]

#: kind -> (argv, words the one-line message must contain)
REFUSALS: dict[str, tuple[list[str], tuple[str, ...]]] = {
    "range": ([*CART, "--demos", "0"], ("demos",)),
    "env id": (["run", "--env", "NoSuchEnv-v0", "--algo", "bc"], ("NoSuchEnv-v0",)),
    "learner's view": ([*CART, "--hide", "99"], ("hide", "[99]", "size 4")),
    "unknown algorithm": (["run", "--env", "CartPole-v1", "--algo", "bcc"], ("'bcc'", "did you mean 'bc'", "dagger")),
    "a param of bc": ([*CART, "--param", "rounds=1"], ("bc takes no params",)),
    "missing expert": ([*CART, "--expert", "/nonexistent/expert"], ("/nonexistent/expert", "card.json")),
    "missing expert zip": ([*CART, "--expert", "/nonexistent/model.zip"], ("/nonexistent/model.zip", "does not exist")),
}



def _param_refusals() -> dict[str, tuple[list[str], tuple[str, ...]]]:
    """An unknown param and its first integer param at -1 (out of range) for every registered
    built-in algorithm whose config has fields."""
    api.load_builtin()
    out: dict[str, tuple[list[str], tuple[str, ...]]] = {}
    for name in ALGORITHMS:
        fields = dataclasses.fields(api.REGISTRY[name].config)
        if not fields:
            continue
        run = ["run", "--env", "CartPole-v1", "--algo", name, "--no-store", "--param"]
        out[f"unknown param of {name}"] = ([*run, "nope=1"], (f"params ({name})", "'nope'", "valid keys"))
        first_int = next(f.name for f in fields if f.type == "int")
        out[f"bad value of {name}"] = ([*run, f"{first_int}=-1"], (f"params ({name})", first_int, "-1"))
    return out


REFUSALS.update(_param_refusals())

_SCRIPT = """
import contextlib, io, json, sys
from alice_il import cli
out = {}
for kind, argv in json.loads(sys.argv[1]).items():
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(argv)
    out[kind] = [code, err.getvalue().strip(), "torch" in sys.modules]
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def refused(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list]:
    env = {**os.environ, "ALICE_IL_DATA": str(tmp_path_factory.mktemp("startup-data")),
           "PYTHONPATH": str(Path(api.__file__).resolve().parents[2]) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    for var in ("ALICE_IL_WORKERS", "ALICE_IL_THREADS"):
        env.pop(var, None)
    p = subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps({k: v[0] for k, v in REFUSALS.items()})],
                       env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.mark.parametrize("kind", list(REFUSALS))
def test_refusal_is_one_line_and_imports_no_torch(refused: dict[str, list], kind: str) -> None:
    code, message, torch_imported = refused[kind]
    assert code == 2 and message.startswith("error: ") and "\n" not in message, message
    assert all(w in message for w in REFUSALS[kind][1]), message
    assert not torch_imported, f"{kind}: torch was imported before the refusal"


def test_builtin_names_are_the_registry() -> None:
    """``ALGORITHMS`` (what an unknown name is checked against, without importing) lists every
    registered built-in with the module that registers it, in the report's order."""
    api.load_builtin()
    builtins = {n: s.source.split(":")[0] for n, s in api.REGISTRY.items() if s.source.split(":")[0] in api.BUILTIN}
    assert sorted(builtins.items()) == sorted(ALGORITHMS.items())
    assert sorted(ALGORITHMS, key=api.order) == list(ALGORITHMS)
