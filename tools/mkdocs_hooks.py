"""mkdocs hooks: the studies (``studies/*/README.md``, outside ``docs/``) and ``CHANGELOG.md`` become
pages of the site, with their links rewritten to the pages they become, so that ``mkdocs build
--strict`` checks them like every other page; the results page's performance profiles are drawn
from the shipped rows."""

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
STUDY_LINK = re.compile(r"\]\((\.\./)?([a-z0-9-]+)/README\.md(#[^)]*)?\)")
DOCS_LINK = re.compile(r"\]\((\.\./)+docs/([^)]+)\)")


def _study_page(text: str, depth: int) -> str:
    """A study README as a site page: ``../x/README.md`` (or ``x/README.md`` from the index)
    becomes ``x.md``; ``../../docs/p.md`` becomes the page ``p.md`` relative to the studies."""
    text = STUDY_LINK.sub(lambda m: f"]({m.group(2)}.md{m.group(3) or ''})", text)
    return DOCS_LINK.sub(lambda m: "](" + "../" * depth + m.group(2) + ")", text)


def on_config(config):
    """The nav's ``Studies: studies/`` entry becomes the index and one page per study folder."""
    names = sorted(p.parent.name for p in (ROOT / "studies").glob("*/README.md"))
    for i, item in enumerate(config["nav"]):
        if isinstance(item, dict) and item.get("Studies") == "studies/":
            config["nav"][i] = {"Studies": [{"Overview": "studies/index.md"}, *({n: f"studies/{n}.md"} for n in names)]}
    return config


def on_files(files: Files, config) -> Files:
    studies = ROOT / "studies"
    files.append(File.generated(config, "studies/index.md", content=_study_page((studies / "README.md").read_text(), 1)))
    for readme in sorted(studies.glob("*/README.md")):
        page = f"studies/{readme.parent.name}.md"
        files.append(File.generated(config, page, content=_study_page(readme.read_text(), 1)))
    files.append(File.generated(config, "changelog.md", content=(ROOT / "CHANGELOG.md").read_text()))
    for path, png in _profiles():
        files.append(File.generated(config, path, content=png))
    return files


def _profiles() -> list[tuple[str, bytes]]:
    """The results page's figures: each suite's performance profile from the shipped rows, drawn at
    build time (``alice_il.experiments.leaderboard.profile``), so no image is kept in git."""
    from alice_il.experiments.leaderboard import PROFILE, profile
    from alice_il.published import shipped_folder, shipped_rows

    rows = shipped_rows(shipped_folder(ROOT))
    out = []
    for suite in sorted({s for r in rows for s in r["suites"]}):
        png = profile(rows, suite)
        if png is not None:
            out.append((PROFILE.format(suite=suite), png))
    return out
