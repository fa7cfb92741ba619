"""The product speaks for itself: no package file, doc or report template cites a document it does not ship."""

from __future__ import annotations

import re
from pathlib import Path

from eval import reproduce_report
from tests.conftest import REPO

OUTSIDE = re.compile(r"\bSPEC\b")
SHIPPED = ("agents", "channel", "training", "eval", "docs")
# Files other parts of the project still have to reword (each must still match, so that the list shrinks).
PENDING: set[str] = set()


def _shipped_files() -> list[Path]:
    files = [REPO / "README.md"]
    for top in SHIPPED:
        files += [p for p in (REPO / top).rglob("*") if p.suffix in (".py", ".md", ".toml") and p.is_file()]
    return files


def test_no_shipped_file_refers_to_an_outside_document() -> None:
    citing = {p.relative_to(REPO).as_posix() for p in _shipped_files() if OUTSIDE.search(p.read_text(encoding="utf-8"))}
    assert citing == PENDING


def test_the_report_template_names_whose_targets_it_states() -> None:
    source = Path(reproduce_report.__file__).read_text(encoding="utf-8")
    assert not OUTSIDE.search(source)
    assert "cenav's own accuracy targets" in reproduce_report.TARGETS_TEXT
    assert "The paper states no such targets" in reproduce_report.TARGETS_TEXT
