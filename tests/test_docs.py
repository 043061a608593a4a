"""The documentation builds and its links resolve: the API reference (pdoc, from the
docstrings), every relative link of the README and docs/, and the public names of
docs/api.md."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import planners
import stljax

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
         *sorted((ROOT / "examples").glob("*.md"))]
LINK = re.compile(r"\]\(([^)#\s]+)?(#[^)\s]*)?\)")
CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)  # fenced blocks and inline code: no links


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of a page's headings."""
    out = set()
    for line in page.read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_and_anchors_resolve(page):
    for target, anchor in LINK.findall(CODE.sub("", page.read_text())):
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        linked = (page.parent / target).resolve() if target else page
        assert linked.exists(), f"{page.name}: broken link {target}"
        if anchor and linked.suffix == ".md":
            assert anchor[1:] in _anchors(linked), f"{page.name}: no heading {target}{anchor}"


def test_api_page_lists_every_public_name():
    text = (ROOT / "docs" / "api.md").read_text()
    for package in (stljax, planners):
        missing = [n for n in package.__all__ if f"`{n}`" not in text]
        assert not missing, f"docs/api.md lacks {package.__name__}: {missing}"


@pytest.mark.slow
def test_the_api_reference_builds(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu", STLKIT_JAX_CACHE_DIR="off")
    run = subprocess.run([sys.executable, "-W", "error", "-m", "pdoc", "-o", str(tmp_path),
                          "stljax", "planners"], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    for page in ("stljax.html", "planners.html"):
        html = (tmp_path / page).read_text()
        assert "robustness" in html or "plan_milp" in html


def test_ci_runs_the_readmes_test_command():
    readme = (ROOT / "README.md").read_text()
    command = re.search(r'pip install -e "\.\[test\]" && \.venv/bin/python (-m pytest [^\n]*)',
                        readme).group(1)
    assert f'"$venv/bin/python" {command}\n' in (ROOT / ".ci" / "run").read_text()
