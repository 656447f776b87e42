"""The product's specification lives in docs/, and everything that cites it points there.

- every ``docs/<page>.md`` cited in the code, the help texts, the OpenAPI descriptions,
  the frontend, the tests, the benchmark and the README exists, and a section named
  after it (``docs/model.md, Thermal model``) is a heading of that page;
- no citation of a spec outside the repository (``DOMAIN section N``, ``DOMAIN.md``)
  remains: a user's clone has only docs/;
- code and tests state rules, not their history: no ``issue N`` or ``session N``.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
THIS = Path(__file__).resolve()
SOURCE_SUFFIXES = {".py", ".js", ".html", ".css", ".md", ".toml", ".cfg", ".ini", ".txt"}

#: ``docs/model.md``; a section may follow after a comma: ``docs/model.md, Thermal model``
CITATION = re.compile(r"docs/([\w/-]+\.md)(?:,\s+([A-Za-z][\w.\-]*(?: [A-Za-z][\w\-]*)*))?")
OUTSIDE_SPEC = re.compile(r"\bDOMAIN\b(?:\s+(?:section|§)|\.md|'s|\s+\d)")
HISTORY = re.compile(r"issue [0-9]+|session [0-9]+", re.IGNORECASE)


def _files(*roots: str, suffixes: set[str] = SOURCE_SUFFIXES) -> list[Path]:
    out: list[Path] = []
    for name in roots:
        path = ROOT / name
        if path.is_file():
            out.append(path)
            continue
        out.extend(p for p in sorted(path.rglob("*")) if p.is_file()
                   and p.suffix in suffixes and "__pycache__" not in p.parts
                   and p.resolve() != THIS)
    assert out, roots
    return out


def _citing_files() -> list[Path]:
    return _files("backend", "frontend", "tests", "bench", "README.md", "Makefile", "docs")


def _headings(page: Path) -> set[str]:
    return {line.lstrip("#").strip() for line in page.read_text(encoding="utf-8").splitlines()
            if line.startswith("#")}


def test_every_cited_docs_page_and_section_exists():
    """A capitalised phrase (or a file name) after ``docs/<page>.md,`` names a section:
    it must be a heading of that page, word for word."""
    cited: dict[tuple[str, str | None], list[str]] = {}
    for path in _citing_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for m in CITATION.finditer(text):
            where = f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}"
            section = m.group(2)
            if section is not None and not (section[0].isupper() or "." in section):
                section = None  # "docs/model.md, with their units": prose, not a section
            cited.setdefault((m.group(1), section), []).append(where)
    assert {page for page, _ in cited} >= {"model.md", "privacy.md", "formats.md",
                                           "forecasts.md", "solver.md", "data.md",
                                           "metrics.md", "architecture.md"}
    missing = []
    for (page, section), where in sorted(cited.items(), key=str):
        target = DOCS / page
        if not target.is_file():
            missing.append(f"docs/{page} (cited at {where[0]})")
        elif section is not None and section not in _headings(target):
            missing.append(f"docs/{page}, {section} (cited at {where[0]})")
    assert not missing, "cited but absent:\n" + "\n".join(missing)


def _slug(heading: str) -> str:
    """The anchor a Markdown renderer (GitHub) gives a heading."""
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def test_every_link_between_docs_pages_lands_on_a_heading():
    broken = []
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text(encoding="utf-8")
        for m in re.finditer(r"\]\(([\w-]+\.md)?(?:#([\w-]+))?\)", text):
            target = DOCS / m.group(1) if m.group(1) else page
            if not target.is_file():
                broken.append(f"{page.name}: {m.group(0)} (no such page)")
            elif m.group(2) and m.group(2) not in {_slug(h) for h in _headings(target)}:
                broken.append(f"{page.name}: {m.group(0)} (no such heading)")
    assert not broken, "\n".join(broken)


def test_every_docs_page_is_listed_in_the_index():
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    pages = sorted(p.name for p in DOCS.glob("*.md") if p.name != "README.md")
    assert pages, "docs/ has no pages"
    assert not [p for p in pages if f"]({p})" not in index]


def test_no_reference_to_a_spec_outside_the_repository():
    found = []
    for path in _files("backend", "frontend", "tests", "bench", "README.md", "Makefile",
                       suffixes=SOURCE_SUFFIXES):
        text = path.read_text(encoding="utf-8", errors="replace")
        for m in OUTSIDE_SPEC.finditer(text):
            found.append(f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}: "
                         f"{m.group(0)!r}")
    assert not found, "cite docs/ instead:\n" + "\n".join(found)


def test_code_and_tests_state_rules_not_their_history():
    paths = [*_files("backend", "tests", "frontend"),
             *(p for p in sorted((ROOT / "bench").glob("*.py")))]
    found = []
    for path in paths:
        text = path.read_text(encoding="utf-8", errors="replace")
        for m in HISTORY.finditer(text):
            found.append(f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}: "
                         f"{m.group(0)!r}")
    assert not found, "say the rule instead:\n" + "\n".join(found)
