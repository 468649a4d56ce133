"""The docstrings' citations point into docs/design.md, at sections that exist there."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
SOURCES = sorted(p for pkg in ("sqp_tube", "solvers") for p in (ROOT / pkg).rglob("*.py"))

_NUMBER = r"\d+(?:\.\d+)*"
#: "design §9", "design §8–9, §12", "design §1, §3–5", "design §9.4"
_CITATION = re.compile(rf"design\s+((?:§\s*{_NUMBER}(?:\s*[–-]\s*{_NUMBER})?(?:,\s*(?=§))?)+)")
_ITEM = re.compile(rf"§\s*({_NUMBER})(?:\s*[–-]\s*({_NUMBER}))?")


def design_sections() -> set[str]:
    """Numbers of the sections and subsections of docs/design.md ("9", "9.3", ...)."""
    heads = re.findall(rf"^#{{2,4}}\s+({_NUMBER})\.?\s", DESIGN.read_text(encoding="utf-8"), flags=re.M)
    return set(heads)


def cited_sections(text: str) -> list[str]:
    """Every section number a text cites as "design §…" (ranges of sections expanded)."""
    out = []
    for m in _CITATION.finditer(text):
        for first, last in _ITEM.findall(m.group(1)):
            if last:
                out += [str(k) for k in range(int(first.split(".")[0]), int(last.split(".")[0]) + 1)]
            else:
                out.append(first)
    return out


def test_the_citation_parser_reads_lists_and_ranges():
    text = "defaults (design §8–9, §12); the box (design §9.3) and design §1, §3–5."
    assert cited_sections(text) == ["8", "9", "12", "9.3", "1", "3", "4", "5"]


def test_design_document_numbers_its_sections():
    sections = design_sections()
    assert {str(k) for k in range(1, 14)} <= sections
    assert {"9.1", "9.2", "9.3", "9.4", "10.1", "10.2", "10.3", "10.4"} <= sections


def test_no_citation_of_a_document_outside_the_repository():
    offenders = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
        for path in SOURCES
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if "SPEC" in line
    ]
    assert offenders == []


def test_every_cited_section_exists():
    sections = design_sections()
    cited = [
        (path.relative_to(ROOT).as_posix(), s) for path in SOURCES for s in cited_sections(path.read_text("utf-8"))
    ]
    assert len(cited) > 80  # the docstrings do cite it
    missing = sorted({(path, s) for path, s in cited if s not in sections})
    assert missing == []
