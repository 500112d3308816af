"""The docs keep their promises about the tree: every test a page names exists (so a guarantee in
docs/security.md or docs/reliability.md always points at a real test), every relative link
resolves, and docs/README.md indexes every page."""
from __future__ import annotations

import re

import pytest

from tests.conftest import REPO

DOCS = REPO / "docs"
PAGES = sorted(DOCS.glob("*.md"))
#: ``tests/x/test_y.py`` or ``tests/x/test_y.py::test_name`` (optionally ``::Class::name``)
TEST_REF = re.compile(r"(tests/[\w/]+\.py)((?:::\w+)*)")
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _pages_and_readme():
    return [*PAGES, REPO / "README.md"]


@pytest.mark.parametrize("page", _pages_and_readme(), ids=lambda p: p.name)
def test_every_named_test_exists(page):
    missing = []
    for m in TEST_REF.finditer(page.read_text()):
        path, names = REPO / m.group(1), [n for n in m.group(2).split("::") if n]
        if not path.is_file():
            missing.append(m.group(0))
            continue
        source = path.read_text()
        for name in names:
            if not re.search(rf"^\s*(?:async\s+)?(?:def|class)\s+{name}\b", source, re.M):
                missing.append(m.group(0))
    assert not missing, f"{page.name} names tests that do not exist: {missing}"


@pytest.mark.parametrize("page", _pages_and_readme(), ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    broken = [t for t in LINK.findall(page.read_text())
              if "://" not in t and not (page.parent / t).exists()]
    assert not broken, f"{page.name} links to missing files: {broken}"


def test_the_index_lists_every_page_and_the_readme_links_the_index():
    index = (DOCS / "README.md").read_text()
    unlisted = [p.name for p in PAGES if p.name != "README.md" and f"]({p.name})" not in index]
    assert not unlisted, f"docs/README.md does not list {unlisted}"
    assert "](docs/README.md)" in (REPO / "README.md").read_text()


def test_the_safety_pages_name_a_test_for_their_guarantees():
    for name in ("security.md", "reliability.md"):
        assert TEST_REF.search((DOCS / name).read_text()), f"{name} names no test"
