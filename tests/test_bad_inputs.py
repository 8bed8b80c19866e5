"""Bad inputs: every one is refused up front with exit code 2 and ONE line naming the field.

One table of CLI cases (run in-process through ``cli.main``), each checked for: exit code 2,
exactly one stderr line, the field named in it, no new results row, no demonstrations written,
and no hang (an alarm per case). Then the security cases (an SB3 zip is code: refused without
``--trust-pickle``; a ``vecnormalize.pkl`` beside it is never loaded unless named; a suite name
cannot write outside the data folder) and the API boundaries (``RunConfig``, ``run_cell``,
``TrainInputs.from_demos``, ``evaluate``, ``load_expert``, a read-only store, strict JSON rows).
"""

from __future__ import annotations

import base64
import hashlib
import json
import pickle
import re
import shutil
import signal
import sqlite3
import sys
import types
import zipfile
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from alice_il import cli
from alice_il.algorithms import api
from alice_il.algorithms.api import TrainInputs
from alice_il.algorithms.bc import BCConfig
from alice_il.algorithms.fit import FitConfig
from alice_il.data import Noise, collect_demos, rollout, save_demos
from alice_il.envs import make, space_of
from alice_il.experiments import runner, validate
from alice_il.experiments.config import ConfigError, RunConfig, json_ready
from alice_il.experiments.store import Store
from alice_il.experts import ExpertError, load_expert
from alice_il.experts.load import TRUST_ENV, ZOO
from alice_il.metrics import evaluate
from alice_il.types import DataError

TINY = ["--demos", "2", "--steps", "20", "--eval-episodes", "1", "--set", "heldout=1", "--json"]
CART = ["run", "--env", "CartPole-v1", "--algo", "bc"]


# --- custom envs and scripted experts ---------------------------------------------------------


class _Env(gym.Env):
    observation_space = spaces.Box(-10, 10, (4,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(4, np.float32), {}

    def step(self, a):
        return np.zeros(4, np.float32), 1.0, False, False, {}


class _BadReset(_Env):
    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(7, np.float32), {}


class _NaNObs(_Env):
    def step(self, a):
        return np.full(4, np.nan, np.float32), 1.0, False, False, {}


class _InfBox(_Env):
    action_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)


class _DiscreteFrom1(_Env):
    action_space = spaces.Discrete(3, start=1)


for _id, _cls, _limit in (("BadIn/NeverEnds-v0", _Env, None), ("BadIn/BadReset-v0", _BadReset, 50),
                          ("BadIn/NaNObs-v0", _NaNObs, 50), ("BadIn/InfBox-v0", _InfBox, 50),
                          ("BadIn/DiscreteFrom1-v0", _DiscreteFrom1, 50)):
    if _id not in gym.registry:
        gym.register(_id, entry_point=_cls, max_episode_steps=_limit)

_mod = types.ModuleType("badin_experts")
_mod.cart_nan = lambda o: np.full(len(o), np.nan)  # type: ignore[attr-defined]
_mod.cart_out_of_range = lambda o: np.full(len(o), 5)  # type: ignore[attr-defined]
_mod.zeros = lambda o: np.zeros(len(o), np.int64)  # type: ignore[attr-defined]
sys.modules["badin_experts"] = _mod


# --- file fixtures (built once) ---------------------------------------------------------------


def _pd(obs):
    return (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64)


class _PD:
    history = 0
    id = "pd"

    def label(self, obs):
        return _pd(np.asarray(obs))

    def act(self, obs, prev, t):
        return self.label(obs)


class _Evil:
    """Unpickling this writes a marker file: proof that code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'a').write('ran')",))


def _expert_dir(root: Path, name: str, edit=None, weights: bytes | None = None) -> str:
    d = root / name
    shutil.copytree(ZOO / "CartPole-v1", d)
    card = json.loads((d / "card.json").read_text())
    if weights is not None:
        (d / "weights.safetensors").write_bytes(weights)
        card["weights_sha256"] = hashlib.sha256(weights).hexdigest()
    if edit:
        edit(card)
    (d / "card.json").write_text(json.dumps(card))
    return str(d)


@pytest.fixture(scope="module")
def fx(tmp_path_factory) -> dict[str, str]:
    from safetensors.torch import load_file, save_file

    root = tmp_path_factory.mktemp("badin-fx")
    f: dict[str, str] = {"root": str(root)}
    good = rollout("CartPole-v1", _PD(), 6, seed=0, max_steps=20)
    save_demos(root / "good.npz", good, {"env_id": "CartPole-v1"})
    with np.load(root / "good.npz") as z:
        base = {k: z[k] for k in z.files}

    def demos(name: str, **changes) -> None:
        arrs = {**base, **changes}
        arrs.pop("states", None)
        np.savez(root / name, **arrs)
        f[name] = str(root / name)

    demos("dim5.npz", obs=np.concatenate([base["obs"], base["obs"][:, :1]], 1))
    demos("act7.npz", acts=np.full_like(base["acts"], 7), labels=np.full_like(base["labels"], 7))
    demos("actfloat.npz", acts=base["acts"].astype(np.float32), labels=base["labels"].astype(np.float32))
    demos("floatlen.npz", lengths=base["lengths"].astype(np.float64))
    empty = {k: base[k][:0] for k in ("obs", "acts", "labels", "rews", "terminated", "truncated")}
    demos("zerotraj.npz", lengths=np.zeros(0, np.int64), **empty)
    f["good.npz"] = str(root / "good.npz")
    # an .npy header claiming a billion floats in a few bytes (would allocate 4 GB)
    with zipfile.ZipFile(root / "lying.npz", "w") as zf:
        with zf.open("obs.npy", "w") as fh:
            np.lib.format.write_array_header_1_0(fh, {"descr": "<f4", "fortran_order": False, "shape": (10**9,)})
        zf.writestr("meta.npy", b"")
    f["lying.npz"] = str(root / "lying.npz")
    # tampered exported experts
    tensors = load_file(str(ZOO / "CartPole-v1" / "weights.safetensors"))
    tensors["layers.0.weight"][0, 0] = float("nan")
    save_file(tensors, str(root / "nan.safetensors"))
    f["exp_nan"] = _expert_dir(root, "exp_nan", weights=(root / "nan.safetensors").read_bytes())
    f["exp_lying"] = _expert_dir(root, "exp_lying", lambda c: c["network"].update(
        n_layers=c["network"]["n_layers"] + 1, sizes=[*c["network"]["sizes"], 2]))
    f["exp_nonetwork"] = _expert_dir(root, "exp_nonetwork", lambda c: c.pop("network"))
    f["exp_obsnorm"] = _expert_dir(root, "exp_obsnorm", lambda c: c.update(obs_norm={"clip": 10.0, "epsilon": 1e-8}))
    f["exp_garbage"] = _expert_dir(root, "exp_garbage", weights=b"\xff" * 64)
    # SB3 zips: a clean one, one whose pickled entry runs code, and an evil vecnormalize.pkl beside a zip
    from stable_baselines3 import PPO

    PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, device="cpu", seed=0).save(root / "clean.zip")
    f["clean.zip"] = str(root / "clean.zip")
    f["marker"] = str(root / "PWNED")
    (root / "evil").mkdir()
    with zipfile.ZipFile(root / "clean.zip") as zin, zipfile.ZipFile(root / "evil" / "model.zip", "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "data":
                j = json.loads(data)
                j["observation_space"][":serialized:"] = base64.b64encode(pickle.dumps(_Evil(root / "PWNED"))).decode()
                data = json.dumps(j).encode()
            zout.writestr(item, data)
    f["evil.zip"] = str(root / "evil" / "model.zip")
    (root / "vn").mkdir()
    shutil.copy(root / "clean.zip", root / "vn" / "model.zip")
    (root / "vn" / "vecnormalize.pkl").write_bytes(pickle.dumps(_Evil(root / "PWNED")))
    f["vn.zip"] = str(root / "vn" / "model.zip")
    # suites
    ok = ('description = "t"\nseeds = 1\n[defaults]\ndemos = 2\nsteps = 20\neval_episodes = 1\nheldout = 1\n'
          '[[grid]]\nenv = "CartPole-v1"\nalgo = ["bc"]\n')
    suites = {
        "ok": ok,
        "unkalgo": ok.replace('["bc"]', '["bc", "bcc"]'),
        "badparam": ok.replace('algo = ["bc"]', 'algo = "dagger"\nparams = [{}, {rounds = -1}]'),
        "syntax": ok.replace("[[grid]]", "[[grid]"),
        "seedsfloat": ok.replace("seeds = 1", "seeds = 1.5"),
        "seedsdup": ok.replace("seeds = 1", "seeds = [0, 0]"),
        "zip": ok.replace('algo = ["bc"]', f'algo = "expert"\nexpert = "{root / "clean.zip"}"'),
        "emptyaxis": ok.replace('["bc"]', "[]"),
        "timeout": ok.replace("seeds = 1", 'seeds = 1\ncell_timeout = "1h"'),
    }
    suites["emptygrid"] = 'description = "t"\nseeds = 1\ngrid = []\n'  # no cells at all (not: one default cell)
    (root / "suites").mkdir()
    for name, text in suites.items():
        (root / "suites" / f"{name}.toml").write_text(text)
        f[f"suite:{name}"] = str(root / "suites" / f"{name}.toml")
    (root / "afile").write_text("x")
    f["afile"] = str(root / "afile")
    return f


@pytest.fixture
def data(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "data"
    monkeypatch.setenv("ALICE_IL_DATA", str(d))
    monkeypatch.delenv(TRUST_ENV, raising=False)
    for var in ("ALICE_IL_WORKERS", "ALICE_IL_THREADS"):
        monkeypatch.delenv(var, raising=False)
    return d


@pytest.fixture(autouse=True)
def _no_hang():
    def boom(*_):
        raise TimeoutError("a bad input hung instead of being refused up front")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _rows(data: Path) -> int:
    p = data / "results.sqlite"
    if not p.is_file():
        return 0
    with sqlite3.connect(p) as db:
        return db.execute("SELECT count(*) FROM results").fetchone()[0]


def _demo_files(data: Path) -> list[Path]:
    return list((data / "demos").glob("*.npz")) if (data / "demos").is_dir() else []


# --- the table --------------------------------------------------------------------------------

# (id, argv with {fixture} placeholders, regex the one stderr line must match, setup)
CASES: list[tuple[str, list[str], str, object]] = [
    ("demos-zero", [*CART, *TINY, "--demos", "0"], r"run\.demos .*\[1, 100000\].*got 0", None),
    ("demos-neg", [*CART, *TINY, "--demos", "-1"], r"run\.demos", None),
    ("demos-huge", [*CART, *TINY, "--demos", "1000000000"], r"run\.demos .*got 1000000000", None),
    ("steps-zero", [*CART, *TINY, "--steps", "0"], r"run\.steps .*got 0", None),
    ("steps-neg", [*CART, *TINY, "--steps", "-5"], r"run\.steps", None),
    ("lr-nan", [*CART, *TINY, "--lr", "nan"], r"run\.lr must be a finite number > 0, got nan", None),
    ("lr-inf", [*CART, *TINY, "--lr", "inf"], r"run\.lr .*got inf", None),
    ("lr-neg", [*CART, *TINY, "--lr", "-1"], r"run\.lr", None),
    ("lr-str", [*CART, *TINY, "--set", "lr=fast"], r"run\.lr must be a number", None),
    ("noise-gt1", [*CART, *TINY, "--noise", "1.5"], r"run\.noise .*\[0, 1\].*1\.5", None),
    ("noise-neg", [*CART, *TINY, "--noise", "-0.2"], r"run\.noise", None),
    ("noise-nan", [*CART, *TINY, "--noise", "nan"], r"run\.noise .*nan", None),
    ("batch-zero", [*CART, *TINY, "--set", "batch_size=0"], r"run\.batch_size", None),
    ("wd-neg", [*CART, *TINY, "--set", "weight_decay=-1"], r"run\.weight_decay", None),
    ("wd-nan", [*CART, *TINY, "--set", "weight_decay=NaN"], r"run\.weight_decay .*nan", None),
    ("valfrac-one", [*CART, *TINY, "--set", "val_fraction=1"], r"run\.val_fraction .*\[0, 1\)", None),
    ("valfrac-gt1", [*CART, *TINY, "--set", "val_fraction=1.5"], r"run\.val_fraction", None),
    ("heldout-neg", [*CART, *TINY, "--set", "heldout=-3"], r"run\.heldout", None),
    ("eval-zero", [*CART, *TINY, "--eval-episodes", "0"], r"run\.eval_episodes", None),
    ("eval-neg", [*CART, *TINY, "--eval-episodes", "-2"], r"run\.eval_episodes", None),
    ("eval-huge", [*CART, *TINY, "--eval-episodes", "100000"], r"run\.eval_episodes .*10000", None),
    ("maxsteps-zero", [*CART, *TINY, "--max-steps", "0"], r"run\.max_steps", None),
    ("maxsteps-neg", [*CART, *TINY, "--max-steps", "-1"], r"run\.max_steps", None),
    ("seed-neg", [*CART, *TINY, "--seed", "-3"], r"run\.seed .*\[0, 2147483648\)", None),
    ("seed-huge", [*CART, *TINY, "--seed", "2147483648"], r"run\.seed", None),
    ("seed-str", [*CART, *TINY, "--seed", "abc"], r"--seed", None),
    ("hide-oob", [*CART, *TINY, "--hide", "99"], r"hide indices \[99\] out of range", None),
    ("hide-neg", [*CART, *TINY, "--hide", "-1"], r"run\.hide index", None),
    ("hide-all", [*CART, *TINY, "--hide", "0,1,2,3"], r"run\.hide hides all 4", None),
    ("hide-str", [*CART, *TINY, "--hide", "a,b"], r"--hide", None),
    ("hidden-zero", [*CART, *TINY, "--hidden", "0"], r"run\.hidden size", None),
    ("hidden-neg", [*CART, *TINY, "--hidden", "-4"], r"run\.hidden size", None),
    ("head-bogus", [*CART, *TINY, "--set", "head=bogus"], r"run\.head must be one of", None),
    ("head-mismatch", [*CART, *TINY, "--set", "head=gaussian"], r"head 'gaussian' does not fit", None),
    ("history-neg", [*CART, *TINY, "--history", "-1"], r"run\.history", None),
    ("history-huge", [*CART, *TINY, "--history", "1000"], r"run\.history .*100", None),
    ("envkw-bogus", [*CART, *TINY, "--set", 'env_kwargs={"bogus": 1}'], r"env_kwargs .*bogus", None),
    ("envkw-horizon", [*CART, *TINY, "--set", 'env_kwargs={"max_episode_steps": 5}'], r"env_kwargs\.max_episode_steps", None),
    ("demos-str", [*CART, "--steps", "20", "--eval-episodes", "1", "--set", "heldout=1", "--json", "--set", "demos=abc"],
     r"run\.demos must be an integer", None),
    ("set-noeq", [*CART, *TINY, "--set", "lr"], r"--set expects KEY=VALUE", None),
    ("set-unknown", [*CART, *TINY, "--set", "heldot=1"], r"'heldot'.*did you mean 'heldout'", None),
    ("preset-unknown", [*CART, *TINY, "--preset", "nosuch/x"], r"preset 'nosuch/x'", None),
    ("env-unknown", ["run", "--env", "NoSuchEnv-v0", "--algo", "bc", *TINY], r"env id 'NoSuchEnv-v0'", None),
    ("env-module", ["run", "--env", "nosuchmodule:Foo-v0", "--algo", "bc", *TINY], r"nosuchmodule", None),
    ("env-no-time-limit", ["run", "--env", "BadIn/NeverEnds-v0", "--algo", "bc", "--expert", "badin_experts:zeros", *TINY],
     r"max_steps: env BadIn/NeverEnds-v0 has no time limit", None),
    ("env-bad-reset", ["run", "--env", "BadIn/BadReset-v0", "--algo", "bc", "--expert", "badin_experts:zeros", *TINY],
     r"observation of shape \(7,\).*from reset", None),
    ("env-nan-obs", ["run", "--env", "BadIn/NaNObs-v0", "--algo", "bc", "--expert", "badin_experts:zeros", *TINY],
     r"non-finite observation", None),
    ("env-id-leading-colon", ["run", "--env", ":CartPole-v1", "--algo", "bc", *TINY], r"malformed env id ':CartPole-v1'",
     None),
    ("env-id-two-colons", ["run", "--env", "gymnasium:CartPole-v1:x", "--algo", "bc", *TINY],
     r"malformed env id 'gymnasium:CartPole-v1:x'.*one colon", None),
    ("env-id-bad-module", ["run", "--env", "1mod:X-v0", "--algo", "bc", *TINY], r"malformed env id '1mod:X-v0'", None),
    ("env-inf-actions", ["run", "--env", "BadIn/InfBox-v0", "--algo", "bc", *TINY], r"infinite bounds.*finite bounds",
     None),
    ("set-conflicts-flag", [*CART, *TINY, "--seed", "2", "--set", "seed=3"],
     r"run\.seed is given twice, by --seed 2 and by --set seed=3", None),
    ("param-huge", [*CART, *TINY, "--param", "x=" + "1" * 100_000], r"--param x: a value of 100,000 characters", None),
    ("env-discrete-start", ["run", "--env", "BadIn/DiscreteFrom1-v0", "--algo", "bc", *TINY],
     r"numbers its actions from 1: .* Discrete\(3\) action space", None),
    ("dataset-noise", [*CART, *TINY, "--dataset", "{good.npz}", "--noise", "0.3"],
     r"run\.noise = 0\.3 cannot apply to demonstrations read from dataset.*set noise = 0", None),
    ("dataset-start-scale", [*CART, *TINY, "--dataset", "{good.npz}", "--set", "demo_start_scale=0"],
     r"run\.demo_start_scale = 0\.0 cannot apply", None),
    ("dataset-exhausted", [*CART, *TINY, "--dataset", "{good.npz}", "--demos", "6"],
     r"run\.heldout = 1 .* none is left for the held-out error; set heldout = 0", None),
    ("dagger-rounds", ["run", "--env", "CartPole-v1", "--algo", "dagger", *TINY, "--param", "rounds=-1"], r"rounds", None),
    ("dagger-beta", ["run", "--env", "CartPole-v1", "--algo", "dagger", *TINY, "--param", "beta_start=2"], r"beta_start", None),
    ("bc-params", [*CART, *TINY, "--alpha", "0.5"], r"bc takes no params", None),
    ("cov-alpha-neg", ["run", "--env", "CartPole-v1", "--algo", "alice-cov", *TINY, "--alpha", "-1"], r"alpha .*>= 0", None),
    ("cov-alpha-nan", ["run", "--env", "CartPole-v1", "--algo", "alice-cov", *TINY, "--alpha", "nan"], r"alpha .*nan", None),
    ("cov-clip", ["run", "--env", "CartPole-v1", "--algo", "alice-cov", *TINY, "--param", "clip=0.5"], r"clip", None),
    ("cov-forward-eval", ["run", "--env", "CartPole-v1", "--algo", "alice-cov", "--variant", "forward", *TINY,
                          "--param", "eval_every=0"], r"eval_every", None),
    ("fail-bandwidth", ["run", "--env", "CartPole-v1", "--algo", "alice-fail", *TINY, "--param", "bandwidth=NaN"],
     r"bandwidth .*nan", None),
    ("fail-lr", ["run", "--env", "CartPole-v1", "--algo", "alice-fail", *TINY, "--param", "lr=0"], r"lr .*> 0", None),
    ("covfail-clip", ["run", "--env", "CartPole-v1", "--algo", "alice-cov-fail", *TINY, "--param", "clip=0.5"],
     r"clip", None),
    ("expert-nan-weights", [*CART, *TINY, "--expert", "{exp_nan}"], r"layers\.0\.weight holds NaN", None),
    ("expert-lying-card", [*CART, *TINY, "--expert", "{exp_lying}"], r"layers\.3\.weight", None),
    ("expert-no-network", [*CART, *TINY, "--expert", "{exp_nonetwork}"], r"'network'", None),
    ("expert-obsnorm", [*CART, *TINY, "--expert", "{exp_obsnorm}"], r"obs_mean", None),
    ("expert-garbage-weights", [*CART, *TINY, "--expert", "{exp_garbage}"], r"cannot read .*weights\.safetensors", None),
    ("expert-scripted-nan", [*CART, *TINY, "--expert", "badin_experts:cart_nan"], r"non-finite", None),
    ("expert-scripted-range", [*CART, *TINY, "--expert", "badin_experts:cart_out_of_range"], r"not actions in 0\.\.1", None),
    ("expert-zip-untrusted", [*CART, *TINY, "--expert", "{clean.zip}"], r"--trust-pickle", None),
    ("expert-evil-zip", [*CART, *TINY, "--expert", "{evil.zip}"], r"--trust-pickle", None),
    ("expert-vn-no-zip", [*CART, *TINY, "--expert-vecnormalize", "x.pkl"], r"--expert-vecnormalize needs --expert", None),
    ("env-workers", [*CART, *TINY], r"\$ALICE_IL_WORKERS .*'abc'", {"ALICE_IL_WORKERS": "abc"}),
    ("env-threads", [*CART, *TINY], r"\$ALICE_IL_THREADS .*got 0", {"ALICE_IL_THREADS": "0"}),
    ("data-is-file", [*CART, *TINY], r"data folder \(\$ALICE_IL_DATA\) .* is a file", {"ALICE_IL_DATA": "{afile}"}),
    ("store-corrupt", [*CART, *TINY], r"results store .*cannot be opened", "corrupt-store"),
    ("store-is-dir", [*CART, *TINY], r"results store .* is a directory", "dir-store"),
    ("bench-unknown-algo", ["bench", "{suite:unkalgo}", "--quiet", "--workers", "1"], r"cell 2 of 2 .*algo 'bcc'", None),
    ("bench-bad-param", ["bench", "{suite:badparam}", "--quiet", "--workers", "1"], r"cell 2 of 2 .*rounds", None),
    ("bench-empty-grid", ["bench", "{suite:emptygrid}", "--quiet", "--report-only"], r"grid must be one or more", None),
    ("bench-empty-axis", ["bench", "{suite:emptyaxis}", "--quiet"], r"grid axis 'algo' is an empty list", None),
    ("bench-syntax", ["bench", "{suite:syntax}", "--quiet"], r"TOML syntax error", None),
    ("bench-seeds-float", ["bench", "{suite:seedsfloat}", "--quiet"], r"seeds must be", None),
    ("bench-seeds-dup", ["bench", "{suite:seedsdup}", "--quiet"], r"seeds lists a seed twice", None),
    ("bench-seeds-zero", ["bench", "{suite:ok}", "--seeds", "0", "--quiet"], r"--seeds .*got 0", None),
    ("bench-seeds-neg", ["bench", "{suite:ok}", "--seeds", "-1", "--quiet"], r"--seeds", None),
    ("bench-workers-zero", ["bench", "{suite:ok}", "--workers", "0", "--quiet"], r"--workers .*got 0", None),
    ("bench-out-file", ["bench", "{suite:ok}", "--out", "{afile}", "--quiet"], r"--out .* is a file", None),
    ("bench-traversal", ["bench", "../../../../x/suites/ok", "--quiet"], r"unknown suite '\.\./", None),
    ("bench-zip-untrusted", ["bench", "{suite:zip}", "--quiet", "--workers", "1"], r"--trust-pickle", None),
    ("bench-cell-timeout-neg", ["bench", "{suite:ok}", "--cell-timeout", "-1", "--quiet"], r"--cell-timeout .*got -1", None),
    ("bench-cell-timeout-str", ["bench", "{suite:timeout}", "--quiet"], r"cell_timeout must be .*'1h'", None),
    ("bench-cell-timeout-ray", ["bench", "{suite:ok}", "--cell-timeout", "5", "--backend", "ray", "--quiet"],
     r"cell_timeout = 5 s applies to the local backend", None),
    ("bench-retry-report-only", ["bench", "{suite:ok}", "--retry-failed", "--report-only", "--quiet"],
     r"--retry-failed .*--report-only", None),
    ("run-cell-timeout-zero", [*CART, *TINY, "--cell-timeout", "0"], r"--cell-timeout .*\(0, .*got 0", None),
    ("demos-info-zero", ["demos", "info", "{zerotraj.npz}"], r"zero trajectories", None),
    ("demos-info-floatlen", ["demos", "info", "{floatlen.npz}"], r"lengths must be a 1-d integer array", None),
    ("demos-info-lying-header", ["demos", "info", "{lying.npz}"], r"obs\.npy claims shape \(1000000000,\)", None),
    ("demos-info-too-big", ["demos", "info", "{good.npz}"], r"inflates to .* bytes, above the 1,000-byte limit", "small-cap"),
    ("collect-n-zero", ["demos", "collect", "--env", "CartPole-v1", "--n", "0", "--out", "{root}/d.npz"], r"--n .*got 0", None),
    ("collect-noise", ["demos", "collect", "--env", "CartPole-v1", "--n", "1", "--noise", "2", "--out", "{root}/d.npz"],
     r"--noise", None),
    ("collect-out-dir", ["demos", "collect", "--env", "CartPole-v1", "--n", "1", "--out", "{root}"], r"--out .* is a directory", None),
    ("collect-no-time-limit", ["demos", "collect", "--env", "BadIn/NeverEnds-v0", "--n", "1", "--out", "{root}/d.npz",
                               "--expert", "badin_experts:zeros"], r"max-steps", None),
    ("diag-dim5", ["diagnose", "--env", "CartPole-v1", "--demos", "{dim5.npz}", "--steps", "20", "--seeds", "1", "--json"],
     r"observations of shape \(5,\), but the env's are \(4,\)", None),
    ("diag-act7", ["diagnose", "--env", "CartPole-v1", "--demos", "{act7.npz}", "--steps", "20", "--seeds", "1", "--json"],
     r"acts have values \[7", None),
    ("diag-actfloat", ["diagnose", "--env", "CartPole-v1", "--demos", "{actfloat.npz}", "--steps", "20", "--json"],
     r"float actions, but the env's actions are discrete", None),
    ("diag-hide", ["diagnose", "--env", "CartPole-v1", "--demos", "{good.npz}", "--hide", "9", "--json"], r"hide indices \[9\]", None),
    ("diag-steps", ["diagnose", "--env", "CartPole-v1", "--demos", "{good.npz}", "--steps", "0", "--json"], r"--steps", None),
    ("diag-start-scale", ["diagnose", "--env", "CartPole-v1", "--demo-start-scale", "-1", "--json"], r"--demo-start-scale", None),
    ("diag-noise-with-demos", ["diagnose", "--env", "CartPole-v1", "--demos", "{good.npz}", "--noise", "0.1", "--json"],
     r"--noise and --demo-start-scale shape generated demonstrations", None),
    ("expert-info-zip", ["expert", "info", "CartPole-v1", "--expert", "{clean.zip}"], r"--trust-pickle", None),
    ("expert-train-seed", ["expert", "train", "CartPole-v1", "--seed", "-1"], r"--seed", None),
]

api.load_builtin()
#: every registered algorithm refuses a param it does not know (or any param, if it takes none)
CASES += [(f"param-unknown-{name}", ["run", "--env", "CartPole-v1", "--algo", name, *TINY, "--param", "roundz=1"],
           rf"'roundz' in params \({re.escape(name)}[ )]|{re.escape(name)} takes no params, got \['roundz'\]", None)
          for name in api.REGISTRY]


def _fill(s: str, fx: dict[str, str]) -> str:
    for k, v in fx.items():
        s = s.replace("{" + k + "}", v)
    return s


def test_the_table_is_large_enough():
    assert len(CASES) >= 60 and len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_stores_nothing(case, fx, data, capsys, monkeypatch):
    _, argv, pattern, setup = case
    if isinstance(setup, dict):
        for k, v in setup.items():
            monkeypatch.setenv(k, _fill(v, fx))
    elif setup == "corrupt-store":
        data.mkdir(parents=True)
        (data / "results.sqlite").write_bytes(b"not a database" * 500)
    elif setup == "dir-store":
        (data / "results.sqlite").mkdir(parents=True)
    elif setup == "small-cap":
        monkeypatch.setattr("alice_il.data.demos.MAX_BYTES", 1000)
    capsys.readouterr()
    code = cli.main([_fill(a, fx) for a in argv])
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (code, out[-500:], err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(pattern, lines[0]), lines[0]
    if setup not in ("corrupt-store", "dir-store"):
        assert _rows(data) == 0
    assert _demo_files(data) == []
    assert not Path(fx["marker"]).exists(), "unpickling ran code"


# --- security ---------------------------------------------------------------------------------


def test_zip_expert_is_accepted_with_trust_pickle_and_a_sibling_vecnormalize_is_ignored(fx, data, capsys):
    code = cli.main(["run", "--env", "CartPole-v1", "--algo", "expert", "--expert", fx["vn.zip"], "--trust-pickle",
                     "--eval-episodes", "1", "--no-store", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["algo"] == "expert"
    assert not Path(fx["marker"]).exists(), "the vecnormalize.pkl beside the zip was unpickled"
    assert load_expert(fx["vn.zip"], "CartPole-v1", trust_pickle=True).card["vecnormalize"] is None


def test_a_named_vecnormalize_needs_trust_too(fx, data):
    vn = str(Path(fx["vn.zip"]).parent / "vecnormalize.pkl")
    with pytest.raises(ExpertError, match="trust-pickle"):
        load_expert(f"{fx['vn.zip']}::{vn}", "CartPole-v1")
    assert not Path(fx["marker"]).exists()


def test_suite_trust_pickle_opts_in(fx, data, tmp_path, capsys):
    text = Path(fx["suite:zip"]).read_text().replace('description = "t"', 'description = "t"\ntrust_pickle = true')
    (tmp_path / "trusted.toml").write_text(text)
    assert cli.main(["bench", str(tmp_path / "trusted.toml"), "--quiet", "--workers", "1", "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    assert _rows(data) == 1


def test_report_dir_stays_inside_the_data_folder(data, tmp_path):
    assert validate.report_dir("quick") == (data / "reports" / "quick").resolve()
    for bad in ("../../x", "../x", "/etc", "a/../../b", ".hidden"):
        with pytest.raises(ConfigError, match="outside"):
            validate.report_dir(bad)
    assert validate.report_dir("../../x", tmp_path / "out") == tmp_path / "out"  # an explicit --out is the user's


# --- API boundaries ---------------------------------------------------------------------------


def _cart_space():
    return space_of(make("CartPole-v1"))


class _WrongShape:
    history = 0

    def act(self, obs, prev, t):
        return np.zeros((len(obs), 3))


API_CASES = [
    ("runconfig-str", lambda fx: RunConfig(demos="abc"), ConfigError, r"demos must be an integer"),
    ("runconfig-range", lambda fx: RunConfig(lr=float("nan")), ConfigError, r"lr must be a finite number > 0"),
    ("run-cell-dup-seeds", lambda fx: runner.run_cell(RunConfig(demos=2, steps=20, eval_episodes=1, heldout=1), [0, 0],
                                                      progress=False), ConfigError, r"seed twice"),
    ("from-demos-dim5", lambda fx: TrainInputs.from_demos(
        [__import__("alice_il.data", fromlist=["load_demos"]).load_demos(fx["dim5.npz"])[0]], "CartPole-v1",
        bc=BCConfig(fit=FitConfig(steps=5))), DataError, r"observations of shape \(5,\)"),
    ("from-demos-seeds", lambda fx: TrainInputs.from_demos([[], []], "CartPole-v1", seeds=[0]), ConfigError,
     r"2 demonstration sets for 1 seeds"),
    ("evaluate-wrong-shape", lambda fx: evaluate(_WrongShape(), "CartPole-v1", n_episodes=1, seed=0, space=_cart_space()),
     DataError, r"shape \(1, 3\), expected \(1,\)"),
    ("load-expert-int", lambda fx: load_expert(5, "CartPole-v1"), ExpertError, r"got 5 \(int\)"),
    ("collect-neg-noise", lambda fx: collect_demos("CartPole-v1", _PD(), 1, seed=0, noise=Noise(eps=-0.5)),
     ConfigError, r"noise eps"),
    ("load-demos-space", lambda fx: __import__("alice_il.data", fromlist=["load_demos"]).load_demos(
        fx["act7.npz"], _cart_space()), DataError, r"not actions in 0\.\.1"),
]


@pytest.mark.parametrize("case", API_CASES, ids=[c[0] for c in API_CASES])
def test_api_bad_input_raises_one_line(case, fx, data):
    _, fn, exc, pattern = case
    with pytest.raises(exc, match=pattern) as e:
        fn(fx)
    assert "\n" not in str(e.value)


def _smoke_config(name: str) -> object:
    """The algorithm's config at its smoke params."""
    spec = api.REGISTRY[name]
    return spec.parse(dict(spec.smoke_params or {}), BCConfig(val_fraction=spec.val_fraction))


def _needing(need: str) -> list[str]:
    return [name for name, spec in api.REGISTRY.items() if need in spec.needs_of(_smoke_config(name))]


def _never_trains(task, cfg):
    raise AssertionError("train ran on a task without what the algorithm needs")


@pytest.mark.parametrize("name", _needing("expert"))
def test_every_algorithm_that_needs_the_expert_refuses_a_task_without_one(name, data):
    task = TrainInputs.from_demos([[]], "CartPole-v1")
    with pytest.raises(ConfigError, match=rf"{re.escape(name)} needs the expert.*expert= to TrainInputs\.from_demos"):
        replace(api.REGISTRY[name], train=_never_trains)(task, _smoke_config(name))


@pytest.mark.parametrize("name", _needing("sim_state"))
def test_every_algorithm_that_needs_a_simulator_state_refuses_a_task_without_one(name, data):
    task = replace(TrainInputs.from_demos([[]], "CartPole-v1"), sim_state=False)
    spec = api.REGISTRY[name]
    with pytest.raises(ConfigError, match=rf"{re.escape(name)} with these params needs a simulator state") as e:
        replace(spec, train=_never_trains)(task, _smoke_config(name))
    assert spec.no_state_hint in str(e.value)


def test_a_read_only_store_is_refused_before_training(data, monkeypatch):
    def no_demos(*a, **k):
        raise AssertionError("demonstrations were collected before the store was checked")

    store = Store(data / "results.sqlite")
    store.db.close()
    store.db = sqlite3.connect(f"file:{data / 'results.sqlite'}?mode=ro", uri=True)
    monkeypatch.setattr(runner, "collect_demos", no_demos)
    with pytest.raises(ConfigError, match="not writable"):
        runner.run_cell(RunConfig(demos=2, steps=20, eval_episodes=1, heldout=1), [0], store=store, progress=False)


def test_non_finite_metrics_are_json_null(data, capsys, monkeypatch):
    assert json_ready({"a": float("nan"), "b": [np.float32("inf"), 1.5], "c": np.int64(3)}) == {"a": None, "b": [None, 1.5], "c": 3}
    monkeypatch.setattr(runner, "normalized_score", lambda *a: float("nan"))

    def strict(s):
        raise AssertionError(f"non-standard JSON constant {s}")

    assert cli.main(["run", "--env", "CartPole-v1", "--algo", "random", "--eval-episodes", "1", "--json"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1], parse_constant=strict)
    assert row["normalized_score"] is None
    with sqlite3.connect(data / "results.sqlite") as db:
        stored = [json.loads(r[0], parse_constant=strict) for r in db.execute("SELECT row FROM results")]
    assert [r["normalized_score"] for r in stored] == [None]


def test_a_dataset_with_fewer_held_out_trajectories_than_asked_says_so(fx, data, capsys):
    """demos + heldout > the dataset's trajectories: the held-out error uses what is left, a
    one-line warning says how many, and the row records it."""
    code = cli.main([*CART, "--dataset", fx["good.npz"], "--demos", "5", "--steps", "20", "--eval-episodes", "1",
                     "--set", "heldout=3", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    assert len(warnings) == 1 and "1 (not heldout = 3) are left" in warnings[0], err
    row = json.loads(out.strip().splitlines()[-1])
    assert row["heldout_trajectories"] == 1 and row["heldout_error"] is not None


def test_a_large_grid_says_what_it_is_doing_before_checking(data, tmp_path, capsys):
    """``--report-only`` (or a run) on a grid of thousands of cells prints what it checks first."""
    lrs = ", ".join(str(0.001 * (i + 1)) for i in range(50))
    wds = ", ".join(str(0.01 * i) for i in range(20))
    (tmp_path / "big.toml").write_text(f'description = "a large grid"\nseeds = 1\n[defaults]\ndemos = 2\nsteps = 10\n'
                                       f'[[grid]]\nenv = "CartPole-v1"\nalgo = "bc"\nlr = [{lrs}]\n'
                                       f'weight_decay = [{wds}]\n')
    assert cli.main(["bench", str(tmp_path / "big.toml"), "--report-only"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert lines[0] == f"suite {tmp_path / 'big.toml'}: 1000 cells; building and checking them", lines
    assert lines[-1].startswith("error: --report-only: no stored rows of suite 'big'")


def test_a_module_prefixed_id_of_a_shipped_env_gets_its_shipped_expert(data, capsys):
    """``gymnasium.envs:CartPole-v1`` imports the module and makes CartPole-v1: its shipped expert is CartPole's."""
    assert cli.main(["run", "--env", "gymnasium.envs:CartPole-v1", "--algo", "expert", "--eval-episodes", "1",
                     "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["return_mean"] == 500.0


def test_a_suite_whose_tables_together_exceed_the_cell_limit_is_refused_before_building_them(data, tmp_path, capsys):
    from alice_il.experiments import suites

    grid = '[[grid]]\nenv = "CartPole-v1"\nalgo = "bc"\nlr = [{}]\n'.format(", ".join(str(0.001 * (i + 1)) for i in range(60)))
    (tmp_path / "wide.toml").write_text('description = "three tables"\nseeds = 1\n' + grid * 3)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(suites, "MAX_CELLS", 100)  # each table (60 cells) is within the limit, the suite (180) is not
        assert cli.main(["bench", str(tmp_path / "wide.toml"), "--report-only"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: suite wide: its [[grid]] tables expand to 180 cells; at most 100 in a suite: split it into several suites", err
