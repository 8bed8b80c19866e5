"""Anyone's algorithm plugs in by import path; the registry is the one list of algorithms.

The plug-in below lives in this test file, outside the package, and uses only the public
contract. It asks the expert for labels on its own states and *claims* in its row info to have
asked none: the row's ``expert_queries`` is the library's count, not the plug-in's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from alice_il import cli, seeds
from alice_il.algorithms import api, bc
from alice_il.data import rollout
from alice_il.envs import make, space_of
from alice_il.experiments.config import ConfigError
from alice_il.experiments.logs import read_scalars
from alice_il.experiments.store import Store

ROOT = Path(__file__).resolve().parents[1]
QUERIED_STATES = 40
api.load_builtin()  # the registry the tests below iterate


@dataclass(frozen=True)
class LabelledBCConfig:
    """BC plus one batch of expert labels on the learner's own states."""

    label_episodes: int = 2
    """Roll-out episodes whose first states the expert labels."""


@api.algorithm("labelled-bc", config=LabelledBCConfig, needs={"demos", "expert"})
def labelled_bc(task: api.TrainInputs, cfg: LabelledBCConfig) -> api.TrainResult:
    """BC, then the expert labels QUERIED_STATES of the BC policy's states (used for nothing)."""
    res = bc.train(task, api.NoConfig())
    for m, p in zip(task.members, res.policies):
        trajs = rollout(task.env_id, p, cfg.label_episodes, seed=seeds.reset_seed(m.seed, "plugin"),
                        env_kwargs=task.env_kwargs)
        obs = np.concatenate([t.obs[:-1] for t in trajs])[:QUERIED_STATES]
        assert m.expert is not None
        m.expert.label(obs)
    return api.TrainResult([api.Trained(p, {"expert_queries": 0}) for p in res.policies],  # a false claim
                           [{"seed": s, "step": 1, "losses/demo": 0.5} for s in task.seeds])


@pytest.fixture(autouse=True)
def _own_data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALICE_IL_DATA", str(tmp_path / "data"))


def test_a_plugin_defined_here_runs_through_bench_with_counted_queries(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    suite = tmp_path / "plug.toml"
    suite.write_text('description = "a plug-in"\nseeds = 2\n[defaults]\ndemos = 3\nsteps = 200\neval_episodes = 2\n'
                     'heldout = 1\n[[grid]]\nenv = "CartPole-v1"\nalgo = "test_plugins:labelled_bc"\n'
                     'params = { label_episodes = 2 }\n')
    assert cli.main(["bench", str(suite), "--out", str(tmp_path / "out"), "--quiet", "--workers", "1"]) == 0
    rows = Store().rows("plug")
    assert len(rows) == 2
    for r in rows:
        assert r["expert_queries"] == QUERIED_STATES  # counted by the library, not the plug-in's claim of 0
        assert r["algo_source"] == "test_plugins:labelled_bc" and r["plugins"]["algo"]
    capsys.readouterr()


def test_plugin_params_are_parsed_strictly_into_its_own_config() -> None:
    spec = api.resolve("test_plugins:labelled_bc")
    assert spec.parse({"label_episodes": 3}, bc=None).label_episodes == 3  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="did you mean 'label_episodes'"):
        spec.parse({"label_episode": 3}, bc=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="not an algorithm"):
        api.resolve("test_plugins:QUERIED_STATES")
    with pytest.raises(ConfigError, match="cannot import the plug-in"):
        api.resolve("no_such_module_here:train")
    assert "labelled-bc" not in api.REGISTRY  # a plug-in loaded by path does not join the built-in list


def test_cli_choices_report_order_and_listing_come_from_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    names = cli.algo_names()
    api.load_builtin()
    assert names == list(api.REGISTRY)
    # every module of api.BUILTIN registers its algorithms, and nothing else registers one
    assert {spec.source.split(":")[0] for spec in api.REGISTRY.values()} == set(api.BUILTIN)
    help_text = next(a.help for a in cli._parser()._subparsers._group_actions[0].choices["run"]._actions  # type: ignore[union-attr]
                     if "--algo" in a.option_strings)
    assert "alice-il algos" in help_text  # the help points at the listing (building it imports no algorithm)
    assert cli.main(["algos"]) == 0
    listing = capsys.readouterr().out
    assert all(f"{n}  (needs:" in listing for n in names)
    # alice's forward candidate restores roll-in states: it needs a simulator state
    assert "alice  (needs: demos, sim_state)" in listing and "bc  (needs: demos)\n" in listing
    from alice_il.experiments.report import _algo_order

    ordered = sorted(names, key=_algo_order)  # report order: the modules' order in api.BUILTIN, then registration
    rank = [api.BUILTIN.index(api.REGISTRY[n].source.split(":")[0]) for n in ordered]
    assert rank == sorted(rank) and ordered == sorted(names, key=lambda n: (api.BUILTIN.index(
        api.REGISTRY[n].source.split(":")[0]), names.index(n)))
    assert sorted(reversed(names), key=_algo_order) == ordered  # whatever order they registered in
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", "bcc", "--no-store"]) == 2
    assert "did you mean 'bc'" in capsys.readouterr().err


@pytest.mark.parametrize("name", list(api.REGISTRY))
def test_algos_lists_every_algorithm_with_its_needs_and_params(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """``alice-il algos`` names each registered algorithm, what it needs at its default params (a
    note when params change that) and every param of every variant."""
    import dataclasses

    from alice_il.algorithms.bc import BCConfig

    spec = api.REGISTRY[name]
    assert cli.main(["algos"]) == 0
    listing = capsys.readouterr().out
    default = spec.parse({}, BCConfig(val_fraction=spec.val_fraction))
    needs = ", ".join(sorted(spec.needs_of(default))) or "nothing"
    note = " at the defaults; some params change it" if spec.needs_for is not None else ""
    from alice_il.algorithms.listing import SEQUENTIAL

    assert f"{name}  (needs: {needs}{note})\n" in listing
    entry = listing[listing.index(f"{name}  (needs:"):].split("\n\n")[0]
    for cls in (spec.variants or {"": spec.config}).values():
        assert all(f"      {f.name} = " in entry for f in dataclasses.fields(cls) if f.name != "bc")
    assert (SEQUENTIAL in entry) == (not spec.batched)


def test_the_shipped_example_reaches_the_expert_on_cartpole(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "examples"), "ALICE_IL_DATA": str(tmp_path / "data")}
    out = subprocess.run([sys.executable, "-m", "alice_il.cli", "run", "--env", "CartPole-v1", "--algo",
                          "softmax_imitation:algorithm", "--demos", "25", "--json", "--eval-episodes", "20"],
                         env=env, capture_output=True, text=True, check=True).stdout
    row = json.loads(out.splitlines()[-1])
    assert row["return_mean"] >= 0.98 * row["expert_return_mean"], row
    assert row["expert_queries"] == 0 and row["algo_version"] == "1.0"


@pytest.mark.parametrize("algo", [*api.REGISTRY, "test_plugins:labelled_bc"])
def test_every_algorithm_writes_tensorboard_scalars_under_log_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                  algo: str) -> None:
    """Every algorithm that learns from demonstrations writes its history (the reference policies,
    which train nothing, write none), at its smoke params."""
    spec = api.resolve(algo)
    params = [a for k, v in (spec.smoke_params or {}).items() for a in ("--param", f"{k}={json.dumps(v)}")]
    log = tmp_path / "logs"
    assert cli.main(["run", "--env", "CartPole-v1", "--algo", algo, "--demos", str(max(3, spec.min_demos)), "--steps",
                     "200", "--eval-episodes", "2", "--max-steps", "60", "--set", "heldout=1", "--no-store", "--json",
                     "--log-dir", str(log), *params]) == 0
    runs = [p for p in log.iterdir() if p.is_dir()] if log.exists() else []
    if "demos" not in spec.needs:
        assert not runs
        return
    assert len(runs) == 1 and (runs[0] / "metrics.csv").exists()
    scalars = read_scalars(runs[0])
    assert scalars and all(tag.startswith("seed0/") for tag in scalars)
    capsys.readouterr()


@pytest.mark.parametrize("reach", [
    lambda c: c._expert, lambda c: c.expert, lambda c: c.__dict__, lambda c: vars(c),
    lambda c: setattr(c, "queries", 0), lambda c: setattr(c, "_count", lambda: 0), lambda c: delattr(c, "_label"),
], ids=["_expert", "expert", "__dict__", "vars", "reset-queries", "replace-counter", "delete-labeller"])
def test_the_counting_expert_has_no_uncounted_path_to_the_expert(pd_expert, reach) -> None:
    pd_expert.space = space_of(make("CartPole-v1"))
    counting = api.CountingExpert(pd_expert)
    obs = np.zeros((7, 4), np.float32)
    counting.label(obs)
    counting.act(obs[:3], None, None)
    with pytest.raises((AttributeError, TypeError)):
        reach(counting)
    assert counting.queries == 10  # every labelled state, and nothing else, counts
