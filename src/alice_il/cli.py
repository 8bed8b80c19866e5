"""Command line: ``alice-il run | bench | demos | expert``. Parses arguments and calls the library."""

from __future__ import annotations

import os

# One BLAS thread per process: on these 2-core machines a multi-threaded OpenBLAS fighting
# another process makes small matmuls 10-100x slower. Set before NumPy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import contextlib
import json
import signal
import sys
import threading
import typing
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def algo_names() -> list[str]:
    """The registered algorithms (the registry is the only list)."""
    from alice_il.algorithms import api

    api.load_builtin()
    return list(api.REGISTRY)


def _ints(s: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in s.split(",") if x.strip()) if s else ()
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 1,3, got {s!r}") from None


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line (``error: ...``, exit 2), like every other bad input; ``--help``
    shows every default. Flags are taken only as spelled in full: an abbreviation (``--trust`` for
    ``--trust-pickle``) is an unknown flag, so no consent or setting is given by a prefix."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends "(default: X)" to a flag's help unless the help already names its default, or the
    default is nothing to show (None, False, an empty list)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return super()._get_help_string(action) or text


#: ``--trust-pickle``'s help: what else grants the same consent.
TRUST_ENV_HELP = ("; $ALICE_IL_TRUST_PICKLE (absolute file paths, separated by os.pathsep) lists files trusted the "
                  "same way, and is how this flag's consent reaches worker processes")


def _trust_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-pickle", action="store_true",
                   help="allow the SB3 .zip given as --expert (and --expert-vecnormalize) to be unpickled: "
                        "unpickling runs the file's code, so only for files you trust" + TRUST_ENV_HELP)
    p.add_argument("--expert-vecnormalize", default=None, metavar="PATH",
                   help="SB3 VecNormalize statistics (vecnormalize.pkl) for a .zip expert; never picked up unless named")


#: Longest value a ``--set`` / ``--param`` may carry (characters).
MAX_VALUE_CHARS = 4096


def _value(s: str) -> Any:
    try:
        return json.loads(s)
    except ValueError:  # not JSON: the string itself
        return s


#: The fields of a preset that size the learner and its budget (not the task, and not its input
#: scaling: a run's input scaling stays the library default unless asked, like a suite cell's).
LEARNER_KNOBS = ("hidden", "steps", "lr", "batch_size")


def _easy_learner(d: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """A run without a preset on an env that has an Easy preset takes that preset's learner and
    budget (``LEARNER_KNOBS``) where no flag or ``--set`` gives them, and a note saying so (printed
    once the run's input has passed its checks): the first run a user types on a MuJoCo env trains
    the benchmark's BC, not a generic small MLP."""
    from alice_il.experiments.presets import PRESETS, easy_preset

    name = easy_preset(str(d["env"]))
    if name is None:
        return d, ""
    knobs = {k: v for k, v in PRESETS[name]["knobs"].items() if k in LEARNER_KNOBS and k not in d}
    shown = ", ".join(f"{k} {v}" for k, v in knobs.items())
    return {**knobs, **d}, (f"no --preset: the learner and budget of {name} ({shown}); flags override" if knobs else "")


def _kv(items: list[str], flag: str = "--set") -> dict[str, Any]:
    from alice_il.experiments.config import ConfigError

    out = {}  # a key given twice: the last value
    for it in items:
        if "=" not in it:
            raise ConfigError(f"{flag} expects KEY=VALUE, got {it[:80]!r}")
        k, v = it.split("=", 1)
        if len(v) > MAX_VALUE_CHARS:
            raise ConfigError(f"{flag} {k.strip()[:80]}: a value of {len(v):,} characters; at most {MAX_VALUE_CHARS:,}")
        out[k.strip()] = _value(v)
    return out


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="alice-il", description="Imitation learning under feedback-driven covariate shift")
    p.add_argument("--version", action=_VersionAction, nargs=0, help="show the version and the code digest, and exit")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="train and evaluate one algorithm on one env; prints a JSON results row last")
    r.add_argument("--env", default=None, help="Gymnasium env id (required unless --preset gives it)")
    r.add_argument("--algo", required=True, metavar="ALGO",
                   help="a registered algorithm (`alice-il algos` lists them with their params) or a plug-in 'package.module:attr'")
    r.add_argument("--demos", type=int, default=25, help="expert demonstration trajectories per seed")
    r.add_argument("--seed", type=int, default=0, help="run seed (demonstrations, initialisation, evaluation episodes)")
    r.add_argument("--expert", default=None, help="zoo (default) | DIR | model.zip | module:attr")
    r.add_argument("--json", action="store_true", help="no progress bars or summary: only the JSON row")
    r.add_argument("--noise", type=float, default=None, help="demonstrator noise (ε for discrete, σ for continuous)")
    r.add_argument("--hide", type=_ints, default=None, help="observation indices hidden from the learner, e.g. 1,3")
    r.add_argument("--history", type=int, default=None, help="previous actions in the learner's input")
    r.add_argument("--hidden", type=_ints, default=None, help="MLP hidden sizes, e.g. 64,64 ('' = linear; default 64)")
    r.add_argument("--steps", type=int, default=None,
                   help="optimisation steps per supervised fit (default: the preset's, else 100000)")
    r.add_argument("--lr", type=float, default=None, help="Adam learning rate (default: the preset's, else 0.001)")
    r.add_argument("--max-steps", type=int, default=None, help="horizon T")
    r.add_argument("--eval-episodes", type=int, default=50, help="evaluation episodes (return and on-policy mismatch)")
    r.add_argument("--variant", choices=["iterative", "forward"], default=None, help="ALICE variant (a param)")
    r.add_argument("--alpha", type=float, default=None, help="ALICE-Cov ratio tempering exponent")
    r.add_argument("--ratio", choices=["logistic", "mlp", "rulsif"], default=None, help="ALICE-Cov density-ratio estimator")
    r.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help="algorithm-specific setting")
    r.add_argument("--preset", default=None, help="difficulty preset, e.g. cartpole/goldilocks (explicit flags override)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any other RunConfig field")
    r.add_argument("--dataset", default=None,
                   help="train on these demonstrations instead of collecting them: FILE.npz | minari:ID | imitation:FILE")
    r.add_argument("--no-store", action="store_true", help="do not record the row in the results database")
    r.add_argument("--log-dir", default=None,
                   help="write the training history (metrics.csv and TensorBoard scalars) under this folder")
    r.add_argument("--cell-timeout", type=float, default=None, metavar="SECONDS",
                   help="run the cell in a child process and stop it (failed) after this many seconds")
    _trust_args(r)

    rs = sub.add_parser("results", help="print the stored results rows (run config flattened into columns), or "
                                         "migrate them across a refactor")
    rs.add_argument("action", nargs="?", choices=["migrate"],
                    help="migrate: re-key the stale rows of the --suite(s) to the installed code, after "
                         "recomputing at least one seed of every cell and finding each bit-identical "
                         "(any difference migrates nothing)")
    rs.add_argument("--suite", action="append", default=None,
                    help="only this suite's rows ('cli': rows of alice-il run); default all (migrate: repeat for "
                         "several suites; required)")
    rs.add_argument("--per-cell", type=int, default=1, metavar="K",
                    help="migrate: seeds recomputed per cell and suite (the K lowest; default 1)")
    rs.add_argument("--dry-run", action="store_true", help="migrate: verify, and write nothing")
    rs_fmt = rs.add_mutually_exclusive_group()
    rs_fmt.add_argument("--csv", action="store_true", help="every flattened column as CSV")
    rs_fmt.add_argument("--json", action="store_true", help="a JSON list of flat rows (every column)")
    rs.add_argument("--where", action="append", default=[], metavar="FIELD=VALUE",
                    help="keep rows whose FIELD equals VALUE (JSON-parsed: steps=1000, params.rounds=10, "
                         "preset=null); repeat to AND them")
    rs_move = rs.add_mutually_exclusive_group()
    rs_move.add_argument("--export", metavar="FILE", default=None,
                         help="write the selected rows (--suite, --where) with their keys and suite labels as "
                              "JSON Lines, to move them to another store or keep them across machines")
    rs_move.add_argument("--import", dest="import_", metavar="FILE", default=None,
                         help="add the rows of an --export file to this store (each key checked against its "
                              "row's config, code and expert, and each row against its content hash, first; "
                              "stored rows are never overwritten)")
    rs.add_argument("--current", action="store_true",
                    help="only rows the installed code and experts make under their keys (not stale ones)")
    rs.add_argument("--allow-unverified", action="store_true",
                    help="with --import: also take rows that carry no content hash (row_digest), made before "
                         "alice-il hashed its rows; their metrics cannot be checked")

    lb = sub.add_parser("leaderboard", help="the suites' ranked tables from the shipped rows and your stored rows")
    lb.add_argument("--suite", action="append", default=None, help="only this suite (repeat for several); default every "
                                                                     "suite with rows")
    lb.add_argument("--out", default=None, help="the Markdown page to write (default: <data>/reports/leaderboard.md)")

    al = sub.add_parser("algos", help="list the algorithms (or describe the named ones, plug-ins too) with their params")
    al.add_argument("names", nargs="*", help="algorithm names or plug-in paths (default: every registered one)")

    b = sub.add_parser("bench", help="run a suite (resumable) and write report.md, results.csv and plots")
    b.add_argument("suite", nargs="?", default=None, help="built-in suite name or path to a .toml suite (see --list)")
    b.add_argument("--list", action="store_true", help="list the benchmark suites with their descriptions (and, in a checkout, the studies)")
    b.add_argument("--seeds", type=int, default=None, help="number of seeds (default: the suite's)")
    b.add_argument("--seed-start", type=int, default=None,
                   help="first seed (a confirmation block, e.g. 1000): seeds K..K+n-1 (default 0)")
    b.add_argument("--out", default=None, help="report folder (default: <data>/reports/<suite>)")
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field in every cell")
    b.add_argument("--workers", type=int, default=None,
                   help="local worker processes for the suite's cells (default: $ALICE_IL_WORKERS or one per core)")
    b.add_argument("--no-batch-seeds", action="store_true",
                   help="train each seed on its own instead of one batched model per cell (slower; for checking)")
    b.add_argument("--seeds-per-job", type=int, default=None, metavar="K",
                   help="split each cell's seeds into jobs of K seeds (trained as one batched model each; default: "
                        "one job per cell, one per seed for an algorithm that trains its seeds one after another, "
                        "as `alice-il algos` says), e.g. 1 to spread a cell over a cluster; rows are the same "
                        "either way")
    b.add_argument("--report-only", action="store_true",
                   help="write the report from the rows already stored; run nothing (lists the missing cells)")
    b.add_argument("--reuse-stale", action="store_true",
                   help="reuse stored rows of the same config made by other code or another expert (marked stale in the report)")
    b.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local worker processes (default) or a Ray cluster (pip install 'alice-il[ray]')")
    b.add_argument("--address", default=None,
                   help="with --backend ray: the cluster to join, HOST:PORT of its GCS | auto (the one `ray start` "
                        "started here) | local (a Ray on loopback for this run; the default unless $RAY_ADDRESS is set)")
    b.add_argument("--cell-timeout", type=float, default=None, metavar="SECONDS",
                   help="stop a job (a cell's seeds) running longer than this and record it failed; "
                        "default: the suite's cell_timeout, 0: no limit")
    b.add_argument("--algo", action="append", default=None, metavar="ALGO",
                   help="join the benchmark: compute only this algorithm's cells (a registered name or a plug-in "
                        "module:attr, at its defaults on every setting where the suite runs bc) and report them "
                        "beside the suite's shipped reference rows; repeat for several")
    b.add_argument("--start-by", type=float, default=None, metavar="MINUTES",
                   help="local backend: start no job after this many minutes; the running jobs finish and are "
                        "stored, and the command exits 3 listing the cells still missing (a run of limited "
                        "length loses no started job; the next run computes the rest)")
    b.add_argument("--retry-failed", action="store_true",
                   help="re-run only the jobs recorded as failed (a plain run re-runs them too, with every missing row)")
    b.add_argument("--quiet", action="store_true", help="no progress bars")
    b.add_argument("--full", action="store_true",
                   help="print the whole report (default: its regimes-at-a-glance table, or its results table, "
                        "and the report's path)")
    b.add_argument("--trust-pickle", action="store_true",
                   help="allow the SB3 .zip experts named by the suite (or --set expert=...) to be unpickled"
                        + TRUST_ENV_HELP)

    d = sub.add_parser("demos", help="collect or inspect demonstrations")
    dsub = d.add_subparsers(dest="demos_cmd", required=True)
    dc = dsub.add_parser("collect", help="roll out an expert and save its trajectories (.npz)")
    dc.add_argument("--env", required=True, help="Gymnasium env id")
    dc.add_argument("--n", type=int, default=25, help="trajectories")
    dc.add_argument("--seed", type=int, default=0, help="base reset seed (episode i resets with seed + i)")
    dc.add_argument("--noise", type=float, default=0.0, help="demonstrator noise (ε discrete, σ continuous); labels stay the expert's")
    dc.add_argument("--expert", default=None, help="zoo (default) | DIR | model.zip | module:attr")
    dc.add_argument("--record-states", action="store_true", help="require and record simulator states")
    dc.add_argument("--max-steps", type=int, default=None, help="horizon T (needed for an env without a time limit)")
    dc.add_argument("--out", required=True, help="output .npz file")
    _trust_args(dc)
    di = dsub.add_parser("info", help="summarise a demonstration file")
    di.add_argument("file", help="an alice-il-demos .npz")
    dx = dsub.add_parser("export", help="write a demonstration file as a local Minari dataset or imitation's fields")
    dx.add_argument("file", help="an alice-il-demos .npz")
    dx.add_argument("--format", required=True, help="minari | imitation")
    dx.add_argument("--id", default=None, help="Minari dataset id NAMESPACE/NAME-vN (--format minari; written under "
                    "$MINARI_DATASETS_PATH when it is set, else $ALICE_IL_DATA/minari)")
    dx.add_argument("--out", default=None, help="output .npz (--format imitation)")
    dx.add_argument("--env", default=None, help="env to check the data against (--format minari; default: the one "
                    "the file records, which must then have no module: part)")
    dm = dsub.add_parser("import", help="read minari:ID or an imitation .npz into an alice-il-demos file")
    dm.add_argument("source", help="minari:ID (a local dataset, looked for under $MINARI_DATASETS_PATH when it is set, "
                    "then $ALICE_IL_DATA/minari; never downloaded) or an imitation .npz")
    dm.add_argument("--out", required=True, help="output .npz file")
    dm.add_argument("--env", default=None, help="env to check the data against (default: the one the source records, "
                    "which must then have no module: part: a data file never chooses a module to import)")

    g = sub.add_parser("diagnose", help="which regime (easy / goldilocks / hard) is a task in, and which algorithm fits")
    g.add_argument("--env", default=None, help="Gymnasium env id (or from --preset / the demonstration file, unless "
                   "the file's has a module: part)")
    g.add_argument("--demos", default=None, help="demonstration file (alice-il-demos); without it they are generated "
                   "from the expert with the preset's (or these flags') demonstrator")
    g.add_argument("--preset", default=None, help="a difficulty preset: its knobs, demonstrator and shipped expert")
    g.add_argument("--n", type=int, default=25, help="demonstrations to generate (no --demos)")
    g.add_argument("--noise", type=float, default=None,
                   help="demonstrator noise when generating: ε (discrete) or Gaussian σ (continuous); default 0")
    g.add_argument("--demo-start-scale", type=float, default=None,
                   help="scale of the demonstrations' reset noise when generating (0 = every one from the mean reset "
                   "state); default 1")
    g.add_argument("--expert", default=None, help="labelling oracle for the on-policy mismatch (default: shipped)")
    g.add_argument("--hide", type=_ints, default=None, help="observation indices hidden from the learner")
    g.add_argument("--hidden", type=_ints, default=None, help="learner MLP hidden sizes")
    g.add_argument("--history", type=int, default=None, help="previous actions in the learner's input")
    g.add_argument("--steps", type=int, default=10_000, help="BC optimisation steps")
    g.add_argument("--seeds", type=int, default=3, help="BC seeds")
    g.add_argument("--episodes", type=int, default=20, help="learner roll-out episodes per seed")
    g.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    _trust_args(g)

    e = sub.add_parser("expert", help="train, list or inspect experts")
    esub = e.add_subparsers(dest="expert_cmd", required=True)
    et = esub.add_parser("train", help="train an expert (its recipe, or one from --algo/--steps), export it pickle-free "
                         "and cache it by hash")
    et.add_argument("env", help="env id: one with a recipe (alice_il.experts.RECIPES), or any env with --algo and --steps")
    et.add_argument("--algo", default=None, help="train with this SB3 algorithm at SB3's defaults instead of the recipe: "
                    "ppo | a2c | dqn | sac | td3 (sbx_* with the train extra)")
    et.add_argument("--steps", type=int, default=None, help="env steps to train for (with --algo: required; else "
                    "overrides the recipe's n_timesteps)")
    et.add_argument("--n-envs", type=int, default=None, help="parallel envs (default 1 with --algo, else the recipe's)")
    et.add_argument("--normalize", action="store_true", help="wrap the envs in VecNormalize (the expert carries the "
                    "observation statistics)")
    et.add_argument("--hyperparams", default=None, metavar="JSON",
                    help="keyword arguments of the SB3 algorithm, e.g. '{\"learning_rate\": 0.001}'")
    et.add_argument("--policy-kwargs", default=None, metavar="JSON",
                    help="SB3 policy_kwargs, e.g. '{\"net_arch\": [64, 64], \"activation_fn\": \"tanh\"}'")
    et.add_argument("--eval-episodes", type=int, default=50, help="episodes the card's return is measured on")
    et.add_argument("--seed", type=int, default=None, help="training seed (default: the recipe's)")
    et.add_argument("--out", default=None, help="also copy the exported expert here")
    et.add_argument("--trust-pickle", action="store_true",
                    help="resume an SB3 run from the checkpoint in its cache folder (model.zip, replay_buffer.pkl, "
                         "vecnormalize.pkl load by unpickling, which runs the files' code: only a checkpoint you "
                         "wrote)" + TRUST_ENV_HELP)
    ex = esub.add_parser("export", help="export an SB3 model (.zip) to the pickle-free format of the shipped experts, "
                         "then usable as --expert DIR without --trust-pickle")
    ex.add_argument("model", help="an SB3 model.zip (PPO, A2C, DQN, SAC, TD3; MLP policy)")
    ex.add_argument("--env", required=True, help="the env id the model was trained on (recorded in the card)")
    ex.add_argument("--out", required=True, help="directory to write weights.safetensors and card.json to")
    ex.add_argument("--vecnormalize", default=None, metavar="PATH",
                    help="the model's VecNormalize statistics (vecnormalize.pkl); never picked up unless named")
    ex.add_argument("--trust-pickle", action="store_true",
                    help="allow the .zip (and --vecnormalize) to be unpickled: unpickling runs the file's code, so only "
                         "for files you trust" + TRUST_ENV_HELP)
    ex.add_argument("--eval-episodes", type=int, default=50, help="episodes the card's return is measured on")
    ei = esub.add_parser("info", help="print an expert's card")
    ei.add_argument("env", help="env id")
    ei.add_argument("--expert", default=None, help="zoo (default) | DIR | model.zip | module:attr")
    _trust_args(ei)
    esub.add_parser("list", help="the shipped experts and their returns")
    return p


def _expert_spec(a: argparse.Namespace, spec: str | None) -> str | None:
    """``--expert`` joined with ``--expert-vecnormalize`` (``MODEL.zip::VN.pkl``); with
    ``--trust-pickle``, the files it names are trusted to be unpickled."""
    from alice_il.experiments.config import ConfigError
    from alice_il.experiments.validate import trust_expert
    from alice_il.experts.spec import VECNORM_SEP

    if a.expert_vecnormalize:
        if not (spec or "").endswith(".zip"):
            raise ConfigError(f"--expert-vecnormalize needs --expert MODEL.zip (an SB3 model), got --expert {spec!r}")
        spec = f"{spec}{VECNORM_SEP}{a.expert_vecnormalize}"
    if a.trust_pickle:
        trust_expert(spec)
    return spec


def _cmd_run(a: argparse.Namespace) -> int:
    from alice_il.experiments.config import (
        ConfigError,
        RunConfig,
        check_preset_key,
        check_range,
        from_dict,
        json_ready,
    )
    from alice_il.experiments.presets import apply_preset
    from alice_il.experiments.suites import MAX_CELL_TIMEOUT
    from alice_il.experiments.validate import (
        check_algorithm,
        check_cell,
        check_data_dir,
        check_torch_free,
        check_writable_dir,
        open_store,
        trust_expert,
    )

    check_data_dir()
    log_root = check_writable_dir(a.log_dir, "--log-dir") if a.log_dir else None
    params = _kv(a.param, "--param")
    for k in ("variant", "alpha", "ratio"):
        if getattr(a, k) is not None:
            params[k] = getattr(a, k)
    flags = {
        "env": a.env, "algo": a.algo, "seed": a.seed, "demos": a.demos, "expert": a.expert, "noise": a.noise,
        "hide": a.hide, "history": a.history, "hidden": a.hidden, "steps": a.steps, "lr": a.lr,
        "max_steps": a.max_steps, "eval_episodes": a.eval_episodes, "preset": a.preset, "dataset": a.dataset,
    }
    # flags left unset fall back to the preset's knobs, then to RunConfig's defaults
    d: dict[str, Any] = {k: list(v) if isinstance(v, tuple) else v for k, v in flags.items() if v is not None}
    d["params"] = params
    sets = _kv(a.set)
    for k in sets.keys() & flags.keys():
        flag = "--" + k.replace("_", "-")
        if any(tok == flag or tok.startswith(flag + "=") for tok in getattr(a, "argv", [])):
            raise ConfigError(f"run.{k} is given twice, by {flag} {flags[k]} and by --set {k}={json.dumps(sets[k])}; "
                              "give it once")
    d.update(sets)
    d, note = _easy_learner(d) if d.get("preset") is None and d.get("env") else (d, "")
    d = apply_preset(check_preset_key(d, "run"))
    if "env" not in d:
        raise ConfigError("give --env ENV (or a --preset that names one)")
    if a.expert_vecnormalize:
        d["expert"] = _expert_spec(a, d.get("expert"))
    cfg = from_dict(RunConfig, d, where="run")
    if a.trust_pickle:
        trust_expert(cfg.expert)
    if a.cell_timeout is not None:
        check_range("--cell-timeout", a.cell_timeout, 0, MAX_CELL_TIMEOUT, lo_open=True,
                    fix="the seconds the cell may run, e.g. 3600")
    _, state_dim = check_torch_free(cfg, [cfg.seed])  # env, horizon, learner's view, algorithm name, expert files
    check_algorithm(cfg, state_dim is not None)  # params, before the store is opened (imports only the algorithm)
    # the runner imports torch: after the checks that need none
    from alice_il.experiments.backends import runs_user_code
    from alice_il.experiments.runner import cell_keys, run_cell, same_results
    from alice_il.utils import set_torch_threads

    set_torch_threads()
    store = None if a.no_store else open_store()
    key = cell_keys(cfg, [cfg.seed])[cfg.seed]
    before = store.get(key) if store else None
    if a.cell_timeout is None and not runs_user_code(cfg):
        row = run_cell(cfg, [cfg.seed], store=store, suite="cli", progress=not a.json, skip_done=False,
                       log_root=log_root)[0]
    else:  # a time limit, or code from outside the package: computed in a worker process, checked here first
        check_cell(cfg, [cfg.seed], store)
        row = _run_in_child(cfg, store, key, log_root, a.cell_timeout)
    if before is not None and store is not None:  # the stored row is kept either way: say whether it reproduced
        diff = same_results(before, row)
        where = ", ".join(store.suites_of(key)) or "?"
        print(f"reproduced the stored row {key} (in {where}) exactly" if not diff else
              f"warning: this row differs from the stored row {key} (in {where}) in {', '.join(diff)}; the stored row "
              "is kept", file=sys.stderr)
    if not a.json:
        if note:
            print(note, file=sys.stderr)
        mm = row.get("mismatch")
        print(f"{row['env']} {row['algo']} seed {row['seed']}: return {row['return_mean']:.1f} ± {row['return_std']:.1f} "
              f"(expert {row['expert_return_mean']:.1f}, random {row['random_return_mean']:.1f}), "
              f"mismatch {mm if mm is None else round(mm, 4)}, {row['wall_s']:.1f} s", file=sys.stderr)
    print(json.dumps(json_ready(row), default=float))  # with its full "config": every setting that made it
    return 0


def _run_in_child(cfg: Any, store: Any, key: str, log_root: Path | None, timeout: float | None) -> dict[str, Any]:
    """The cell computed in a worker process (killed after ``timeout`` seconds, if given), its row
    stored here: ``run --cell-timeout``, and every cell that runs code from outside the package."""
    from alice_il.experiments.backends import Job, run_local
    from alice_il.experiments.runner import config_key, refs_key

    got: list[dict[str, Any]] = []
    run_local([Job(cfg, (cfg.seed,), None, str(log_root) if log_root else None)], lambda i, rows: got.extend(rows), 1,
              timeout=timeout)  # a failure is raised as the one-line CellFailed
    row = got[0]
    if store is not None:
        store.put_many([(key, config_key(row["config"]), row["config"], row)], "cli")
        store.put_ref(refs_key(cfg, row.get("expert_digest")), [row["expert_return_mean"], row["random_return_mean"]])
    return row


def _cmd_algos(a: argparse.Namespace) -> int:
    from alice_il.algorithms import api
    from alice_il.experiments.provenance import code_digest

    specs = [api.resolve(n) for n in (a.names or algo_names())]
    print("\n\n".join(f"{api.describe(s)}\n    code digest of its rows: {code_digest(s.name)}" for s in specs))
    return 0


class _VersionAction(argparse.Action):
    """``--version``, computed only when asked (the code digest imports and hashes the package)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: Any, values: Any, option: Any = None) -> None:
        print(_version())
        parser.exit()


def _version() -> str:
    from alice_il import __version__
    from alice_il.experiments.provenance import code_digest

    return f"alice-il {__version__} (code digest {code_digest()}; a row's own: alice-il algos)"


def _list_suites() -> None:
    """The benchmark suites (and ``scaling``) with their descriptions; then the studies of a
    checkout's ``studies/`` folder, which run by path."""
    import importlib

    from alice_il.experiments.suites import SCALING, benchmark_suites, load_suite, studies

    def line(name: str, desc: str) -> str:
        desc = " ".join(desc.split())
        return f"{name:34s} {desc[:140] + ('…' if len(desc) > 140 else '')}"

    for name in benchmark_suites():
        print(line(name, load_suite(name).description))
    scaling = importlib.import_module(f"alice_il.science.{SCALING}").__doc__ or ""
    print(line(SCALING, scaling.split("\n", 1)[0].replace("``", "")))
    found = studies()
    if found:
        print("\nstudies (run by path: alice-il bench studies/NAME/suite.toml):")
        for p in found:
            print(line(p.parent.name, load_suite(str(p)).description))


def _cmd_bench(a: argparse.Namespace) -> int:
    from alice_il.experiments.config import ConfigError
    from alice_il.experiments.suites import load_suite

    if a.list:
        _list_suites()
        return 0
    if a.suite is None:
        raise ConfigError("bench needs a suite: a built-in name (alice-il bench --list) or a path to a .toml file")
    from alice_il.experiments.validate import check_data_dir, check_writable_dir, open_store, trust_expert

    check_data_dir()
    overrides = _kv(a.set) or None
    if a.out is not None:
        check_writable_dir(a.out, "--out")
    if a.suite != "scaling":  # an unknown suite or a bad file: refused before the runner (torch) is imported
        cells = load_suite(a.suite, overrides=overrides).cells
        for cell in cells if a.trust_pickle else []:
            trust_expert(cell.expert)
    from alice_il.experiments.bench import SuiteFailed, SuiteStopped, run_suite

    store = open_store(read_only=a.report_only)  # --report-only reads rows, never writes the store
    failed, stopped = None, None
    try:
        out = run_suite(a.suite, seeds=a.seeds, seed_start=a.seed_start, out=a.out, overrides=overrides,
                        progress=not a.quiet, workers=a.workers, batch_seeds=not a.no_batch_seeds,
                        seeds_per_job=a.seeds_per_job, report_only=a.report_only, store=store, reuse_stale=a.reuse_stale, backend=a.backend,
                        address=a.address, retry_failed=a.retry_failed, cell_timeout=a.cell_timeout,
                        only_algos=a.algo, start_by=a.start_by)
    except SuiteFailed as e:
        out, failed = e.out, e
    except SuiteStopped as e:
        out, stopped = e.out, e
    finally:
        store.close()
    from alice_il.experiments.report import summary

    report = (out / "report.md").read_text()
    print(report if a.full else f"{summary(report)}\nFull report: {out / 'report.md'}")
    print(f"wrote {out / 'report.md'}, {out / 'results.csv'} and plots in {out}", file=sys.stderr)
    if stopped is not None:
        print(f"stopped: {stopped}", file=sys.stderr)
        return 3
    if failed is None:
        return 0
    print(f"error: suite {failed.suite}: {len(failed.errors)} of {failed.jobs} jobs failed; the other rows are stored "
          f"and `alice-il bench {a.suite} --retry-failed` re-runs the failed ones:", file=sys.stderr)
    for line in failed.errors:
        print(f"error: {line}", file=sys.stderr)
    return 1


def _import_results(path: str, allow_unverified: bool) -> int:
    from alice_il.experiments.store import import_rows, read_export
    from alice_il.experiments.validate import check_data_dir, open_store

    entries = read_export(path, allow_unverified)  # every line checked before anything is created or written
    check_data_dir()
    store = open_store()
    try:
        new = import_rows(store, entries)
    finally:
        store.close()
    print(f"imported {new} new rows of {len(entries)} from {path} into {store.path}", file=sys.stderr)
    return 0


def _cmd_leaderboard(a: argparse.Namespace) -> int:
    """The shipped reference rows and the store's rows (read-only), one key once, per suite: the
    ranked table and the regimes at a glance (``alice_il.published.leaderboard``); rows the
    installed code would not reproduce are counted per suite."""
    from alice_il.experiments import shipped
    from alice_il.experiments.config import ConfigError
    from alice_il.experiments.leaderboard import PROFILE, leaderboard, profile
    from alice_il.experiments.validate import open_store
    from alice_il.utils import atomic_write_bytes, atomic_write_text, data_dir

    entries = {k: (row, suites) for k, row, suites in shipped.entries()}
    store = open_store(read_only=True)
    try:
        for k, row, suites in store.entries():
            old = entries.get(k)
            entries[k] = (row, sorted(set(suites) | set(old[1] if old else [])))
    finally:
        store.close()
    rows = [{**row, "suites": suites} for row, suites in entries.values()]
    names = sorted({s for r in rows for s in r["suites"]})
    for s in a.suite or []:
        if s not in names:
            raise ConfigError(f"leaderboard --suite {s!r}: no shipped or stored rows belong to it; suites with rows: "
                              f"{', '.join(names) or 'none'}")
    page = ["# Leaderboard", ""]
    out = Path(a.out) if a.out else data_dir() / "reports" / "leaderboard.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    for suite in a.suite or names:
        mine = [r for r in rows if suite in r["suites"]]
        stale = shipped.stale([("", r, []) for r in mine if ":" not in str(r.get("algo"))])
        page += [f"## {suite}", ""]
        if stale:
            page += [f"**{len(stale)} of {len(mine)} rows were made by other code or another expert than the installed "
                     f"ones** (`alice-il bench {suite}` recomputes them).", ""]
        png = profile(rows, suite)
        if png is not None:
            fig = out.parent / PROFILE.format(suite=suite)
            atomic_write_bytes(fig, png)
        page += [*leaderboard(rows, suite, figure=png is not None), ""]
    atomic_write_text(out, "\n".join(page))
    print("\n".join(page))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _migrate_results(a: argparse.Namespace) -> int:
    from alice_il.experiments.config import ConfigError
    from alice_il.experiments.validate import open_store

    if not a.suite:
        raise ConfigError("results migrate needs --suite NAME (repeat it for several suites)")
    if a.where or a.csv or a.json or a.export or a.import_ or a.allow_unverified or a.current:
        raise ConfigError("results migrate takes --suite, --per-cell and --dry-run only")
    from alice_il.experiments import migrate
    from alice_il.utils import set_torch_threads

    store = open_store(read_only=a.dry_run)
    set_torch_threads()
    try:
        return migrate.run(store, a.suite, a.per_cell, a.dry_run)
    finally:
        store.close()


def _cmd_results(a: argparse.Namespace) -> int:
    """Reads the store read-only (``--import`` alone writes it)."""
    import csv
    import io

    from alice_il.experiments.config import ConfigError, json_ready
    from alice_il.experiments.report import columns, flatten, matches, results_table
    from alice_il.experiments.validate import open_store

    if a.action == "migrate":
        return _migrate_results(a)
    if a.per_cell != 1 or a.dry_run:
        raise ConfigError("--per-cell and --dry-run are for `alice-il results migrate`")
    if a.suite is not None and len(a.suite) > 1:
        raise ConfigError(f"--suite given {len(a.suite)} times ({', '.join(a.suite)}); give one (several are for "
                          "`results migrate`)")
    a.suite = a.suite[0] if a.suite else None
    where = _kv(a.where, "--where")
    if a.allow_unverified and not a.import_:
        raise ConfigError("--allow-unverified is for --import FILE: it lets rows without a row_digest in")
    if a.import_:
        return _import_results(a.import_, a.allow_unverified)
    store = open_store(read_only=True)
    none_yet = "" if store.path.exists() else f" (no results store at {store.path} yet)"
    try:
        if a.suite is not None:
            suites = [r[0] for r in store.db.execute("SELECT DISTINCT suite FROM members ORDER BY suite")]
            if a.suite not in suites:
                raise ConfigError(f"--suite {a.suite!r}: no stored rows belong to it; suites in {store.path}: "
                                  f"{', '.join(suites) or 'none'}")
        entries = store.entries(a.suite)
    finally:
        store.close()
    rows = [row for _, row, _ in entries]
    flat = [flatten(r) for r in rows]
    known = {k for f in flat for k in f}
    for k in where:
        if flat and k not in known:
            raise ConfigError(f"--where {k}: no stored row has this field; fields: {', '.join(sorted(known))}")
    keep = [i for i, f in enumerate(flat) if all(matches(f.get(k), v) for k, v in where.items())]
    if a.current:
        from alice_il.experiments.shipped import stale

        old = {id(e[1]) for e in stale([entries[i] for i in keep])}
        keep = [i for i in keep if id(entries[i][1]) not in old]
    if a.export:
        from alice_il.experiments.store import export_rows

        n = export_rows([entries[i] for i in keep], a.export)
        print(f"exported {n} rows to {a.export}", file=sys.stderr)
        return 0
    if a.json:
        print(json.dumps(json_ready([flat[i] for i in keep])))
    elif a.csv:
        cols = columns([flat[i] for i in keep])
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(cols)
        for j in range(len(keep)):
            w.writerow([json.dumps(v[j]) if isinstance(v[j], list | dict) else v[j] for v in cols.values()])
        print(buf.getvalue(), end="")
    else:
        print(results_table([rows[i] for i in keep]))
    print(f"{len(keep)} of {len(rows)} rows{none_yet}", file=sys.stderr)
    return 0


def _cmd_demos(a: argparse.Namespace) -> int:
    from alice_il.data import Noise, load_demos, rollout, save_demos, summarize
    from alice_il.data.demos import MAX_DEMOS, resolve_record_states
    from alice_il.experiments.config import LIMITS, SEED_LIMIT, check_range
    from alice_il.experiments.validate import check_data_dir, check_out_file, check_task

    if a.demos_cmd == "info":
        trajs, meta = load_demos(a.file)
        print(summarize(trajs, meta))
        return 0
    if a.demos_cmd in ("export", "import"):
        return _cmd_demos_convert(a)
    check_data_dir()
    check_range("--n", a.n, 1, MAX_DEMOS, integer=True)
    check_range("--seed", a.seed, 0, SEED_LIMIT, integer=True, hi_open=True)
    check_range("--noise", a.noise, 0, 1, fix="ε (discrete) or σ in half-ranges (continuous)")
    env_kwargs = {}
    if a.max_steps is not None:
        check_range("--max-steps", a.max_steps, 1, LIMITS["max_steps"], integer=True)
        env_kwargs["max_episode_steps"] = a.max_steps
    out = check_out_file(a.out)
    space, _ = check_task(a.env, env_kwargs, "--max-steps")
    from alice_il.experts import load_expert
    from alice_il.utils import set_torch_threads

    set_torch_threads()
    expert = load_expert(_expert_spec(a, a.expert), a.env)
    noise = Noise(eps=a.noise) if space.discrete else Noise(sigma=a.noise)
    resolve_record_states(a.env, None, a.record_states or False)  # --record-states on an env without state: refuse now
    trajs = rollout(a.env, expert, a.n, seed=a.seed, noise=noise, record_states=a.record_states, progress=True, desc="demos",
                    env_kwargs=env_kwargs)
    meta = {"env_id": a.env, "expert": expert.id, "n": a.n, "seed": a.seed, "noise": {"eps": noise.eps, "sigma": noise.sigma},
            "record_states": a.record_states, "env_kwargs": env_kwargs}
    path = save_demos(out, trajs, meta)
    print(summarize(trajs, {**meta, "format": "alice-il-demos", "version": 1}))
    print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_demos_convert(a: argparse.Namespace) -> int:
    """``demos export`` (ours -> Minari / imitation) and ``demos import`` (Minari / imitation -> ours)."""
    from alice_il.data import datasets as ds
    from alice_il.data import load_demos, save_demos, summarize
    from alice_il.data.demos import recorded_env
    from alice_il.experiments.config import ConfigError, check_choice
    from alice_il.experiments.validate import check_data_dir, check_out_file

    if a.demos_cmd == "export":
        check_choice("--format", a.format, ("minari", "imitation"))
        if a.format == "minari":
            if a.id is None:
                raise ConfigError("--format minari needs --id NAMESPACE/NAME-vN, the Minari dataset id to create")
            if a.out is not None:
                raise ConfigError("--out is for --format imitation; a Minari dataset goes under $MINARI_DATASETS_PATH "
                                  "when it is set, else $ALICE_IL_DATA/minari, named by --id")
            ds.check_dataset_id(a.id)
            check_data_dir()
            trajs, meta = load_demos(a.file)
            root, where = ds.minari_write_root()
            path = ds.export_minari(trajs, meta, a.id, recorded_env(meta, a.file, a.env), root=root)
            print(f"wrote minari:{a.id} ({len(trajs)} trajectories) at {path}, {where}", file=sys.stderr)
            return 0
        if a.out is None:
            raise ConfigError("--format imitation writes a file: give --out FILE.npz")
        if a.id is not None or a.env is not None:
            raise ConfigError(f"{'--id' if a.id is not None else '--env'} is for --format minari; with --format "
                              "imitation give --out FILE.npz")
        out = check_out_file(a.out)
        trajs, meta = load_demos(a.file)
        path = ds.export_imitation(trajs, meta, out)
        print(f"wrote {path} ({len(trajs)} trajectories, imitation's fields)", file=sys.stderr)
        return 0
    out = check_out_file(a.out)
    trajs, meta = ds.load_dataset(a.source)
    env_id = recorded_env(meta, a.source, a.env)
    env_kwargs = (meta.get("env_kwargs") or {}) if env_id == meta.get("env_id") else {}
    space, state_dim = ds.env_space(env_id, env_kwargs)
    ds.check_fit(trajs, space, where=f"{a.source} (on {env_id})", state_dim=state_dim, dataset_space=ds.declared_space(meta))
    keep = {k: v for k, v in meta.items() if k not in ("source", "source_format", "demos_digest", "has_states")}
    meta = {**keep, "env_id": env_id, "env_kwargs": env_kwargs, "imported_from": meta["source"],
            "imported_format": meta["source_format"]}
    path = save_demos(out, trajs, meta)
    print(summarize(trajs, {**meta, "format": "alice-il-demos", "version": 1}))
    print(f"wrote {path} (labels from {meta['labels_from']})", file=sys.stderr)
    return 0


def _cmd_diagnose(a: argparse.Namespace) -> int:
    from dataclasses import asdict

    from alice_il import seeds as streams
    from alice_il.algorithms.bc import BCConfig
    from alice_il.algorithms.fit import FitConfig
    from alice_il.data import Noise, collect_demos, load_demos
    from alice_il.data.demos import MAX_DEMOS, recorded_env
    from alice_il.experiments.config import (
        LIMITS,
        ConfigError,
        check_preset_key,
        check_range,
        check_view,
        json_ready,
    )
    from alice_il.experiments.diagnose import diagnose
    from alice_il.experiments.presets import apply_preset
    from alice_il.experiments.validate import check_data_dir, check_learner, check_task
    from alice_il.experts import load_expert
    from alice_il.policies import PolicyConfig
    from alice_il.types import check_trajectories

    check_data_dir()
    for flag, value, lo, hi in (("--n", a.n, 4, MAX_DEMOS), ("--steps", a.steps, 1, LIMITS["steps"]),
                                ("--seeds", a.seeds, 1, 100), ("--episodes", a.episodes, 1, LIMITS["eval_episodes"])):
        check_range(flag, value, lo, hi, integer=True)
    for flag, value, fix in (("--noise", a.noise, "ε (discrete) or σ in half-ranges (continuous)"),
                             ("--demo-start-scale", a.demo_start_scale, "1 = the env's own initial states")):
        if value is not None:
            check_range(flag, value, 0, 1, fix=fix)
    if a.demos and (a.noise is not None or a.demo_start_scale is not None):
        raise ConfigError("--noise and --demo-start-scale shape generated demonstrations; drop them with --demos FILE")
    given = {"preset": a.preset, "env": a.env, "hide": a.hide, "hidden": a.hidden, "history": a.history,
             "noise": a.noise, "demo_start_scale": a.demo_start_scale}
    knobs = apply_preset(check_preset_key({k: v for k, v in given.items() if v is not None}, "diagnose"))
    meta: dict[str, Any] = {}
    trajs = None
    if a.demos:
        trajs, meta = load_demos(a.demos)
    env_id = knobs.get("env") or (recorded_env(meta, f"--demos {a.demos}") if a.demos else None)
    if not env_id or not isinstance(env_id, str):
        raise ConfigError("give --env (or --preset, or a demonstration file that records its env)")
    env_kwargs = dict(knobs.get("env_kwargs") or {})
    if knobs.get("max_steps") is not None:
        env_kwargs["max_episode_steps"] = int(knobs["max_steps"])
    pcfg = PolicyConfig(hidden=tuple(knobs.get("hidden", (64,))), hide=tuple(knobs.get("hide", ())), history=int(knobs.get("history", 0)))
    check_view(pcfg.hide, pcfg.hidden, pcfg.history)
    space, state_dim = check_task(env_id, env_kwargs, "diagnose: max_steps")
    check_learner(pcfg.hide, pcfg.hidden, pcfg.history, pcfg.head, space, "diagnose")
    if trajs is not None:
        check_trajectories(trajs, space, where=f"--demos {a.demos}", state_dim=state_dim)
    from alice_il.utils import set_torch_threads

    set_torch_threads()
    expert = load_expert(_expert_spec(a, a.expert or knobs.get("expert")), env_id)  # a preset may name its expert
    if trajs is None:
        noise = float(knobs.get("noise", 0.0))
        trajs = collect_demos(env_id, expert, a.n, seed=streams.reset_seed(0, "diagnose", 2), env_kwargs=env_kwargs,
                              noise=Noise(eps=noise) if space.discrete else Noise(sigma=noise),
                              start_scale=float(knobs.get("demo_start_scale", 1.0)))  # the preset's (or flags') demonstrator
    fit = FitConfig(steps=a.steps, standardize=str(knobs.get("standardize", FitConfig().standardize)))  # its learner
    d = diagnose(env_id, trajs, space, expert, BCConfig(policy=pcfg, fit=fit), seeds=a.seeds,
                 episodes=a.episodes, env_kwargs=env_kwargs, progress=not a.json)
    if a.json:
        print(json.dumps(json_ready(asdict(d))))
    else:
        print(d.report())
    return 0


def _cmd_expert(a: argparse.Namespace) -> int:
    from alice_il import experts
    from alice_il.experiments.config import LIMITS, SEED_LIMIT, check_range
    from alice_il.experiments.validate import check_data_dir, check_writable_dir

    if a.expert_cmd == "list":
        for env_id in experts.shipped_experts():
            card = experts.load_expert(None, env_id).card
            print(f"{env_id:20s} {card.get('algo', '?'):5s} return {card.get('return_mean', float('nan')):.1f} ± {card.get('return_std', float('nan')):.1f}")
        return 0
    if a.expert_cmd == "info":
        print(json.dumps(experts.load_expert(_expert_spec(a, a.expert), a.env).card, indent=2))
        return 0
    check_range("--eval-episodes", a.eval_episodes, 1, LIMITS["eval_episodes"], integer=True)
    from alice_il.utils import set_torch_threads

    set_torch_threads()
    if a.expert_cmd == "export":
        from alice_il.experts.training.train import export_zip

        card = export_zip(a.model, a.env, a.out, vecnormalize=a.vecnormalize, trust_pickle=a.trust_pickle,
                          eval_episodes=a.eval_episodes)
        print(json.dumps(card, indent=2))
        print(f"exported {a.model} to {a.out} (return {card['return_mean']:.1f} ± {card['return_std']:.1f}); use it with "
              f"--expert {a.out} (no --trust-pickle needed)", file=sys.stderr)
        return 0
    check_data_dir()
    kw: dict[str, Any] = {"trust_pickle": a.trust_pickle, "eval_episodes": a.eval_episodes}
    recipe = _flag_recipe(a)
    if recipe is not None:
        kw["recipe"] = recipe
    if a.seed is not None:
        check_range("--seed", a.seed, 0, SEED_LIMIT, integer=True, hi_open=True)
        kw["seed"] = a.seed
    kw["out_dir"] = check_writable_dir(a.out, "--out") if a.out else None
    path = experts.train_expert(a.env, **kw)
    print(json.dumps(experts.load_expert(str(path), a.env).card, indent=2))
    print(f"expert in {path}", file=sys.stderr)
    return 0


def _flag_recipe(a: argparse.Namespace) -> dict[str, Any] | None:
    """``expert train``'s recipe flags as a recipe (``--algo``: a whole recipe from the flags, SB3's
    defaults otherwise) or an override of the env's recipe (no ``--algo``); None without flags."""
    from alice_il.experiments.config import ConfigError
    from alice_il.experts.training.recipes import RECIPES, flag_recipe

    def obj(flag: str, text: str | None) -> dict[str, Any] | None:
        if text is None:
            return None
        try:
            v = json.loads(text)
        except ValueError as e:
            raise ConfigError(f"{flag} {text[:80]!r} is not JSON ({e}); give a JSON object, e.g. '{{\"net_arch\": [64, 64]}}'") from None
        if not isinstance(v, dict):
            raise ConfigError(f"{flag} must be a JSON object, got {text[:80]!r}")
        return v

    hp, pk = obj("--hyperparams", a.hyperparams), obj("--policy-kwargs", a.policy_kwargs)
    if a.algo is not None:
        if a.steps is None:
            raise ConfigError(f"--algo {a.algo} needs --steps N, the env steps to train for (e.g. --steps 100000)")
        try:
            recipe = flag_recipe(a.algo.lower(), a.steps, n_envs=a.n_envs, normalize=a.normalize, hyperparams=hp,
                                 policy_kwargs=pk)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        from alice_il.experts.training.train import check_algo_fits

        check_algo_fits(a.env, recipe["algo"])  # before saying it trains
        print(f"training {a.env} from the flags' recipe: {recipe['source']}", file=sys.stderr)
        return recipe
    given = {k: v for k, v in (("n_timesteps", a.steps), ("n_envs", a.n_envs)) if v is not None}
    if a.normalize:
        given["normalize"] = True
    if not given and hp is None and pk is None:
        return None
    for flag, v in (("--steps", a.steps), ("--n-envs", a.n_envs)):
        if v is not None and v < 1:
            raise ConfigError(f"{flag} must be a positive integer, got {v}")
    base = RECIPES.get(a.env)
    if base is None:  # no recipe to override: the refusal names --algo
        return given
    if hp is not None:
        given["hyperparams"] = {**base["hyperparams"], **hp}
    if pk is not None:
        given["policy_kwargs"] = {**base["policy_kwargs"], **pk}
    return given


def _show_warning(message: Warning | str, category: type[Warning], *_: Any, **__: Any) -> None:
    """A warning is one line on stderr: ``warning: <message>``."""
    from alice_il.utils import one_line

    print(f"warning: {one_line(Exception(str(message)))}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    try:
        a = _parser().parse_args(argv)
        a.argv = list(sys.argv[1:] if argv is None else argv)  # which flags were given, for conflicts
    except SystemExit as e:  # a usage error (one line, already printed) or --help
        return e.code if isinstance(e.code, int) else 2
    from alice_il.envs import EnvError, SimulatorError
    from alice_il.types import ConfigError, DataError, ExpertError

    errors: tuple[type[BaseException], ...] = (ConfigError, DataError, EnvError, SimulatorError, ExpertError)
    warnings.showwarning = _show_warning
    with _noting_interrupts():
        return _dispatch(a, errors)


@contextlib.contextmanager
def _noting_interrupts() -> Iterator[None]:
    """SIGINT (Ctrl-C) is noted (``utils.INTERRUPTED``) before it interrupts as usual, so a
    ``KeyboardInterrupt`` a plug-in raises itself is told apart from the user stopping the run."""
    from alice_il.utils import INTERRUPTED

    def note(signum: int, frame: Any) -> None:
        INTERRUPTED.set()
        signal.default_int_handler(signum, frame)

    INTERRUPTED.clear()
    try:
        old = signal.signal(signal.SIGINT, note)
    except ValueError:  # not the main thread: interrupts stay as they are
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _dispatch(a: argparse.Namespace, errors: tuple[type[BaseException], ...]) -> int:
    import sqlite3

    from alice_il.experiments.config import CellFailed
    from alice_il.experiments.validate import check_env_vars
    from alice_il.utils import interrupted_by_signal, one_line

    try:
        check_env_vars()
        cmds = {"run": _cmd_run, "bench": _cmd_bench, "demos": _cmd_demos, "expert": _cmd_expert, "diagnose": _cmd_diagnose,
                "algos": _cmd_algos, "results": _cmd_results, "leaderboard": _cmd_leaderboard}
        return cmds[a.cmd](a)
    except errors as e:
        print(f"error: {one_line(e)}", file=sys.stderr)
        return 2
    except CellFailed as e:  # a computation that started and failed (the one line names the cell and the cause)
        print(f"error: {one_line(e)}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader went away (e.g. `| head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (sqlite3.Error, OSError) as e:  # a file or database the checks could not foresee (disk full, a race)
        print(f"error: {type(e).__name__}: {one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if not interrupted_by_signal():  # raised by code, not by Ctrl-C
            print("error: the command stopped on a KeyboardInterrupt raised by its code (a plug-in?), not by Ctrl-C",
                  file=sys.stderr)
            return 1
        print("interrupted: rows already finished are kept in the results database; re-run to resume", file=sys.stderr)
        return 130


def entry() -> None:
    """The ``alice-il`` console script: ``main()``, then exit. Threads a plug-in or env left running
    get a few seconds to end; then the process exits anyway, with a one-line warning, instead of
    waiting for them forever."""
    code = main()
    lingering = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    for t in lingering:
        t.join(timeout=2.0)
    lingering = [t for t in lingering if t.is_alive()]
    if lingering:
        names = ", ".join(t.name for t in lingering[:3])
        print(f"warning: {len(lingering)} thread(s) still running after the command finished ({names}); exiting "
              "without waiting for them", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":
    entry()
