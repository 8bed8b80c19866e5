"""Every study in ``studies/`` runs from its folder: its ``suite.toml`` says ``kind = "study"``,
loads, and every cell's env, expert, algorithm and params check out (no training) — or, for a
study that ran on options this version no longer has, it names that ``commit``, which exists,
and running it here is refused in one line; its README gives the question, the seeds, the
result, the commit and the decision."""

import re
import subprocess
import tomllib
from pathlib import Path

import pytest

from alice_il.experiments.config import ConfigError
from alice_il.experiments.suites import load_suite
from alice_il.experiments.validate import check_suite

STUDIES = Path(__file__).resolve().parents[1] / "studies"
FOLDERS = sorted(p for p in STUDIES.iterdir() if p.is_dir())
HEADINGS = ["## Question", "## Seeds", "## Result", "## Commit", "## Decision"]


def test_the_studies_folder_is_there():
    assert len(FOLDERS) >= 20 and (STUDIES / "README.md").is_file()


def test_the_index_lists_every_study():
    index = (STUDIES / "README.md").read_text()
    missing = [f.name for f in FOLDERS if f"[{f.name}]({f.name}/README.md)" not in index]
    assert not missing, f"studies/README.md: add a row for {missing}"


@pytest.mark.parametrize("folder", [f for f in FOLDERS if (f / "suite.toml").exists()], ids=lambda f: f.name)
def test_every_study_loads_and_validates(folder):
    suite_file = folder / "suite.toml"
    assert tomllib.loads(suite_file.read_text()).get("kind") == "study", f"{suite_file}: says kind = \"study\""
    suite = load_suite(str(suite_file))
    assert suite.kind == "study" and suite.name == folder.name and suite.cells and suite.seeds
    if suite.commit is None:
        check_suite(suite, suite.seeds, write=False)
        return
    root = STUDIES.parent
    assert subprocess.run(["git", "cat-file", "-e", f"{suite.commit}^{{commit}}"], cwd=root).returncode == 0, \
        f"{suite_file}: commit {suite.commit} is not in this repository"
    assert suite.commit in (folder / "README.md").read_text(), f"{folder.name}: its README names commit {suite.commit}"


def test_a_study_on_removed_options_is_refused_in_one_line(tmp_path):
    study = tmp_path / "old-study"
    study.mkdir()
    (study / "suite.toml").write_text('kind = "study"\ncommit = "aede325"\nseeds = [0]\n'
                                      '[[grid]]\nalgo = "alice"\nparams = { forward_candidate = true }\n')
    suite = load_suite(str(study / "suite.toml"))
    with pytest.raises(ConfigError) as e:
        check_suite(suite, suite.seeds, write=False)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("study old-study ran on commit aede325; its params (alice: "
                                               "forward_candidate = True) are not in this version")
    assert msg.endswith("run it from a checkout of aede325")


@pytest.mark.parametrize("commit", ["xyz1234", "abc", 1234567])
def test_a_bad_commit_is_refused(tmp_path, commit):
    f = tmp_path / "suite.toml"
    f.write_text(f'kind = "study"\ncommit = {commit!r}\n'.replace("'", '"'))
    with pytest.raises(ConfigError, match="commit must be a git commit"):
        load_suite(str(f))


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda f: f.name)
def test_every_study_has_a_readme_with_the_record(folder):
    readme = folder / "README.md"
    assert readme.is_file(), f"{folder.name}: no README.md"
    text = readme.read_text()
    assert text.startswith(f"# {folder.name}\n"), f"{readme}: starts with '# {folder.name}'"
    at = [text.find(f"\n{h}\n") for h in HEADINGS]
    assert -1 not in at and at == sorted(at), f"{readme}: needs the headings {HEADINGS}, in that order"
    assert re.search(r"\b[0-9a-f]{7,40}\b", text[at[3]:at[4]]), f"{readme}: the commit section names a commit"
    if not (folder / "suite.toml").exists():  # a study measured outside any suite says so
        assert "no suite file" in text, f"{readme}: a study without suite.toml says 'no suite file'"
    else:
        seeds = text[at[1]:at[2]]
        assert re.search(r"\d", seeds), f"{readme}: the seeds section names the seeds"
