"""The documentation's references: every relative link and every file path it names exists.

The README and ``docs/`` point readers at pictures, other pages and the research scripts that
produced a figure; when a section moves (e.g. to ``docs/validation-history.md``) or a script is
renamed, a dangling reference would only be found by a reader.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]  # research reports too
LINK = re.compile(r"\]\(([^)\s]+)\)")  # [text](target) and ![alt](target)
# a path in backticks that starts at a top-level folder of the repository, e.g.
# `docs/research/clipping/exposure.py`, `benchmarks/accuracy.py` (arguments after a space
# and glob patterns are not paths; hidden folders such as benchmarks/.cache/ are outputs)
PATH = re.compile(r"`((?:docs|benchmarks|tools|src|tests)/[\w./-]+)")


def _links(page: Path) -> list[str]:
    out = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        target = target.split("#", 1)[0]
        if target and "://" not in target and not target.startswith("mailto:"):
            out.append(target)
    return out


def test_the_pages_are_found():
    assert (ROOT / "README.md").is_file()
    assert len(PAGES) > 5


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    missing = [t for t in _links(page) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_named_file_exists(page):
    text = page.read_text(encoding="utf-8")
    named = {
        p.rstrip(".")
        for p in PATH.findall(text)
        if "*" not in p and not any(part.startswith(".") for part in Path(p).parts)
    }
    missing = sorted(p for p in named if not (ROOT / p).exists())
    assert not missing, f"{page.relative_to(ROOT)} names missing files: {missing}"


def test_the_link_pattern_finds_links(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("![a](img/x.png) [b](other.md#part) [c](https://example.org)\n")
    assert _links(page) == ["img/x.png", "other.md"]
