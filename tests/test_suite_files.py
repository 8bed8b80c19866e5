"""Suite files: the ``kind`` field, named lists (``[sets]``), the benchmark list, and the pinned
cells of every shipped suite and study (their row keys follow from these configs)."""

from pathlib import Path

import pytest

from alice_il import cli
from alice_il.experiments.config import ConfigError, to_dict
from alice_il.experiments.suites import benchmark_suites, builtin_suites, load_suite, studies
from alice_il.utils import stable_hash

ROOT = Path(__file__).resolve().parents[1]

#: Cells per suite and a hash of their run configs (``to_dict``), in order. A row's key is its
#: config with the code and expert digests, so these pins hold every stored row's key: change
#: one only on purpose (a new cell, a preset's knobs), never as a side effect of a file's layout.
PINNED = {
    "easy-classic": (9, "2666f8153070d524"),
    "easy-mujoco": (15, "cda9e620e7fe6b7a"),
    "latching": (7, "65e91b90d2f3e388"),
    "quick": (8, "2ee845abaf208d09"),
    "regimes": (182, "47db17cf625cdf21"),
    "regimes-confirm": (66, "0559a4d7cf2353dc"),
    "regimes-mujoco": (94, "9f07405e6163fca4"),
    "alice-calibrate-4": (10, "c0bf4aa5700744c6"),
    "alice-cost-confirm": (14, "57b94f81a10fe840"),
    "alice-cost-tradeoff": (35, "8c720bd95642c0c9"),
    "alice-confirm": (36, "a647afc4d3749bbe"),
    "alice-confirm-3": (36, "3b83acf4f7dbf372"),
    "alice-confirm-4": (26, "69c7a3d2b3505759"),
    "alice-halfcheetah": (4, "8ff8ef91e971f8b3"),
    "bc-checkpoint-mujoco": (30, "264369dd7799f680"),
    "cartpole-candidates": (6, "45c1d63048d79521"),
    "cartpole-goldilocks-h": (2, "8218556a300b6ff6"),
    "dagger-budget": (30, "f5c661cd157b3219"),
    "dagger-reference": (18, "c4d9347ccb56f7ed"),
    "dagger-reference-confirm": (8, "9dd47996c851a2dc"),
    "easy-classic-oldbc": (2, "70d09395ff6d73f6"),
    "fail-cartpole": (6, "2f0aad074e151747"),
    "fail-guard": (2, "4aad424b3014412a"),
    "fail-guard-confirm": (4, "c8fcdeabe8399822"),
    "fail-start": (9, "b2e23e3d44c8643d"),
    "fail-walker2d": (4, "66fd7aa140d78610"),
    "goldilocks-cartpole": (12, "044e05f2f3af7330"),
    "goldilocks-cartpole-diagnostics": (8, "4a5da2e0f775a2d1"),
    "hard-candidates": (9, "86796c3415aad6f9"),
    "hard-candidates-confirm": (4, "196bee91fef6b20f"),
    "mujoco-algos": (23, "12943fcd3a835624"),
    "mujoco-fail-lr": (5, "3160290c158b2be9"),
    "mujoco-preset-candidates": (51, "cac7628f75625c3e"),
    "mujoco-presets-confirm": (24, "7bfe44176a3c16e6"),
    "walker2d-budget": (2, "cad05d28f913894e"),
    "yellow-light-hard": (2, "141191e891f368b3"),
    "zq-mujoco": (14, "44450e3bd0b6e60c"),
}
BENCHMARKS = ["easy-classic", "easy-mujoco", "latching", "quick", "regimes", "regimes-confirm", "regimes-mujoco"]


def _source(name: str) -> str:
    return name if name in BENCHMARKS else str(ROOT / "studies" / name / "suite.toml")


def test_the_shipped_suites_are_the_benchmarks_and_every_study_is_pinned():
    assert builtin_suites() == benchmark_suites() == BENCHMARKS
    assert sorted(p.parent.name for p in studies(ROOT / "studies")) == sorted(set(PINNED) - set(BENCHMARKS))


@pytest.mark.parametrize("name", sorted(PINNED))
def test_a_suites_cells_are_pinned(name):
    s = load_suite(_source(name))
    assert s.name == name  # studies/NAME/suite.toml keeps the name its rows are labelled with
    assert (len(s.cells), stable_hash([to_dict(c) for c in s.cells], n=16)) == PINNED[name]


def _suite(tmp_path: Path, text: str, name: str = "s.toml") -> str:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return str(p)


GRID = '[defaults]\nsteps = 100\n[[grid]]\nalgo = "bc"\n'


@pytest.mark.parametrize("text, kind", [
    (GRID, "study"),  # a user's file without a kind is a study
    ('kind = "study"\n' + GRID, "study"),
    ('kind = "benchmark"\n' + GRID, "benchmark"),
])
def test_kind_is_read_and_defaults_to_study(tmp_path, text, kind):
    assert load_suite(_suite(tmp_path, text)).kind == kind


@pytest.mark.parametrize("text, msg", [
    ('kind = "bench"\n' + GRID, r"kind must be one of 'benchmark', 'study', got 'bench'"),
    ("kind = 1\n" + GRID, r"kind must be one of .*got 1"),
    ("sets = 3\n" + GRID, r"sets must be a table"),
    ('[sets]\nenvs = []\n' + GRID, r"sets.envs must be a non-empty list"),
    ('[sets]\nenvs = "CartPole-v1"\n' + GRID, r"sets.envs must be a non-empty list"),
    ('[sets]\nenvs = ["CartPole-v1"]\n[[grid]]\nenv = "@env"\nalgo = "bc"\n', r"env = '@env' names no list in \[sets\]; its lists: envs"),
    ('[[grid]]\npreset = "@classic"\n', r"preset = '@classic' names no list .*add a \[sets\] table"),
    ('[sets]\nenvs = ["CartPole-v1"]\n[defaults]\nenv = "@envs"\n', r"\[defaults\] env = '@envs': a named list is a grid axis"),
    ('kinds = "study"\n' + GRID, r"unknown top-level key 'kinds'"),
])
def test_a_bad_kind_or_set_is_one_line_naming_it(tmp_path, text, msg):
    with pytest.raises(ConfigError, match=msg) as e:
        load_suite(_suite(tmp_path, text))
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("named, literal", [
    ('[sets]\nclassic = ["cartpole/easy", "mountaincar/goldilocks"]\n[[grid]]\npreset = "@classic"\nalgo = ["bc", "dagger"]\n'
     '[[grid]]\npreset = "@classic"\nalgo = "dart"\n',
     '[[grid]]\npreset = ["cartpole/easy", "mountaincar/goldilocks"]\nalgo = ["bc", "dagger"]\n'
     '[[grid]]\npreset = ["cartpole/easy", "mountaincar/goldilocks"]\nalgo = "dart"\n'),
    ('[sets]\nalgos = ["expert", "bc"]\n[[grid]]\nenv = "CartPole-v1"\nalgo = "@algos"\n',
     '[[grid]]\nenv = "CartPole-v1"\nalgo = ["expert", "bc"]\n'),
    ('[sets]\nmasks = [[1], [1, 3]]\n[[grid]]\nhide = "@masks"\n', '[[grid]]\nhide = [[1], [1, 3]]\n'),  # an axis of lists
    ('[sets]\nmask = [1, 3]\n[[grid]]\nhide = "@mask"\n', '[[grid]]\nhide = [1, 3]\n'),  # one list-valued field
])
def test_a_named_list_gives_the_cells_of_the_list_written_out(tmp_path, named, literal):
    a, b = load_suite(_suite(tmp_path, named, "a.toml")), load_suite(_suite(tmp_path, literal, "b.toml"))
    assert [to_dict(c) for c in a.cells] == [to_dict(c) for c in b.cells] and a.cells


def test_a_study_runs_by_path_under_its_folders_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _suite(tmp_path, 'kind = "study"\n' + GRID, "studies/tiny/suite.toml")
    for path in ("studies/tiny/suite.toml", str(tmp_path / "studies/tiny/suite.toml")):
        assert load_suite(path).name == "tiny"  # its report folder and its rows' suite label
    assert load_suite(_suite(tmp_path, GRID, "other.toml")).name == "other"
    assert cli.main(["bench", "tiny", "--quiet"]) == 2  # a study is not a built-in name: the path is the fix
    assert "error: suite 'tiny' is a study, not a built-in suite: run it by path, alice-il bench studies/tiny/suite.toml" \
        in capsys.readouterr().err


def test_list_shows_the_benchmark_suites_and_scaling_then_a_checkouts_studies(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no studies/ folder here: the installed package's view
    assert cli.main(["bench", "--list"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert names == [*BENCHMARKS, "scaling"]
    monkeypatch.chdir(ROOT)
    assert cli.main(["bench", "--list"]) == 0
    out = capsys.readouterr().out
    head, _, tail = out.partition("\nstudies (run by path: alice-il bench studies/NAME/suite.toml):\n")
    assert [line.split()[0] for line in head.splitlines() if line.strip()] == [*BENCHMARKS, "scaling"]
    assert [line.split()[0] for line in tail.splitlines()] == sorted(set(PINNED) - set(BENCHMARKS))
