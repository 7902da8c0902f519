"""The documentation lives in the repository: no citation of a file outside it, every page of
the site's nav exists (and every page is in the nav), and the site builds strictly."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: Folders whose Python files must not cite the external specification.
CODE_DIRS = ("scmarl", "benchmarks", "examples", "scripts", "tests")
#: Citations of the specification file that lived outside the repository: its name followed by
#: a section sign, its file name, or its path under shared/. The character class keeps this file
#: from matching itself.
EXTERNAL_CITATION = re.compile(r"\bSPE[C]\s*§|\bSPE[C]\.md\b|shared/SPE[C]\b")
#: Wall-clock bound of the strict build [s] (it takes a few seconds).
BUILD_TIMEOUT_S = 120


def _nav_pages(node) -> list[str]:
    """Every Markdown path of an mkdocs ``nav`` (nested lists and one-key dicts)."""
    if isinstance(node, str):
        return [node] if node.endswith(".md") else []
    if isinstance(node, dict):
        return [p for v in node.values() for p in _nav_pages(v)]
    if isinstance(node, list):
        return [p for v in node for p in _nav_pages(v)]
    return []


def _nav() -> list[str]:
    yaml = pytest.importorskip("yaml")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    pages = _nav_pages(config.get("nav"))
    assert pages, "mkdocs.yml has no nav"
    return pages


def test_code_does_not_cite_external_spec():
    hits = []
    for folder in CODE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
                if EXTERNAL_CITATION.search(line):
                    hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not hits, "cite docs/*.md or the paper instead:\n" + "\n".join(hits)


def test_docs_and_readme_do_not_cite_external_spec():
    files = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
    if (ROOT / "benchmarks" / "README.md").exists():
        files.append(ROOT / "benchmarks" / "README.md")
    hits = [
        f"{p.relative_to(ROOT)}:{i}"
        for p in files
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1)
        if EXTERNAL_CITATION.search(line)
    ]
    assert not hits, hits


def test_every_nav_page_exists():
    missing = [p for p in _nav() if not (DOCS / p).is_file()]
    assert not missing, f"pages in mkdocs.yml's nav but not in docs/: {missing}"


def test_every_page_is_in_the_nav():
    nav = set(_nav())
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert not sorted(pages - nav), f"pages in docs/ missing from the nav: {sorted(pages - nav)}"


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    pytest.importorskip("material")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict"]  # not --quiet: it hides warnings
    out = subprocess.run(
        [*cmd, "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=BUILD_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "reference" / "physics" / "index.html").is_file()
