"""Every paper cited by its short name in the code and the docs is named in
``docs/references.md``, and nothing cites a file a clone does not have."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CITATION = re.compile(r"(?<![\w,.:/#-])(00\d)(?![\w,.:/-])")
"""Three digits from 00 standing alone: a short name (not part of 1,000, 0.001 or a path)."""
SKIP = {
    ".git",
    ".venv-test",
    ".venv-dev",
    ".venv",
    "node_modules",
    "fixtures",
    "replication",
    "__pycache__",
}


def sources() -> list[Path]:
    return sorted(
        p
        for p in ROOT.rglob("*")
        if p.is_file()
        and p.suffix in {".py", ".md", ".html", ".js"}
        and not SKIP & set(p.relative_to(ROOT).parts)
    )


def named_papers() -> set[str]:
    table = (ROOT / "docs" / "references.md").read_text()
    return set(re.findall(r"^\| (\w+) \| ", table, flags=re.MULTILINE)) - {"short"}


def test_the_references_name_the_five_papers() -> None:
    assert {"000", "001", "002", "003", "004"} <= named_papers()


def test_every_short_name_cited_is_in_the_references() -> None:
    cited: dict[str, set[str]] = {}
    for path in sources():
        for match in CITATION.finditer(path.read_text(errors="ignore")):
            cited.setdefault(match.group(1), set()).add(str(path.relative_to(ROOT)))
    assert len(cited.get("000", ())) > 5  # the scan reads the code, not an empty tree
    assert {k: v for k, v in cited.items() if k not in named_papers()} == {}


def test_no_file_cites_the_specification_outside_the_repository() -> None:
    offenders = [
        str(p.relative_to(ROOT))
        for p in sources()
        if re.search(r"(?<![\w/])reference\.md", p.read_text(errors="ignore"))
        and p.name != "test_references.py"
    ]
    assert offenders == []
