"""The project speaks of itself only: no issue numbers, work sessions or rounds, dates, or paths
outside the repository in its code, tests, docs and benchmarks (history goes to CHANGELOG.md and
the commit messages), and every relative link in the docs points at a file of the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from helpers.paths import REPO

SUFFIXES = {".py", ".md", ".sh", ".toml", ".cfg", ".txt", ".c", ".yaml", ".yml"}
FOLDERS = ("src", "tests", "docs", "bench", "examples")
TOP = ("README.md", "CHANGELOG.md", "pyproject.toml", "setup.py")
# the project's history, or a place a user of the package does not have
FORBIDDEN = {
    "an issue number": r"\b[Ii]ssues? ?#?\d+",
    "a numbered work session": r"\b[Ss]ession \d+",
    "a numbered work round": r"\b(?:work )?[Rr]ound \d+\b",
    "a numbered pass": r"\b(?:first|second|third|fourth|fifth|sixth|seventh|eighth) pass\b",
    "a date": r"\b20\d\d-[01]\d-[0-3]\d\b",
    "a path beside the repository": r"\.\./shared|\bshared/[A-Za-z]",
}


def _files() -> list[Path]:
    out = [REPO / t for t in TOP if (REPO / t).is_file()]
    for folder in FOLDERS:
        out += [
            p
            for p in sorted((REPO / folder).rglob("*"))
            if p.is_file() and p.suffix in SUFFIXES and p.resolve() != Path(__file__).resolve()
        ]
    return out


FILES = _files()


def test_the_scan_covers_the_project():
    names = {p.relative_to(REPO).as_posix() for p in FILES}
    assert {"README.md", "src/smnet_cli/cli/invert.py", "docs/results.md"} <= names


@pytest.mark.parametrize("what", sorted(FORBIDDEN))
def test_no_file_names_the_projects_history_or_outside_paths(what):
    pattern = re.compile(FORBIDDEN[what])
    hits = [
        f"{p.relative_to(REPO)}:{i}: {line.strip()[:100]}"
        for p in FILES
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
        if pattern.search(line)
    ]
    assert hits == [], f"{what} in:\n" + "\n".join(hits)


LINK = re.compile(r"\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_relative_links_in_the_docs_point_at_files_and_headings_that_exist():
    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    if (REPO / "CHANGELOG.md").is_file():
        pages.append(REPO / "CHANGELOG.md")
    broken = []
    for page in pages:
        for target in LINK.findall(page.read_text()):
            if re.match(r"[a-z]+:", target):  # http:, mailto: ...
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists() or REPO.resolve() not in [dest, *dest.parents]:
                broken.append(f"{page.name}: {target}")
                continue
            if anchor and dest.suffix == ".md":
                heads = [
                    _anchor(m.group(1))
                    for m in re.finditer(r"^#+ (.+)$", dest.read_text(), re.MULTILINE)
                ]
                if anchor not in heads:
                    broken.append(f"{page.name}: {target} (no such heading)")
    assert broken == [], "\n".join(broken)
