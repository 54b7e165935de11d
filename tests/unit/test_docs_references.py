"""The docs' cross-references hold (issue 16, item 4): the conventions the code cites are in the
repository, every citation names a section that exists, and every relative link of the README and
docs/ reaches a file (and, for a link with #anchor into a page, a heading of that page)."""

from __future__ import annotations

import re
import subprocess

import pytest

from armtrak_bench.paths import PROJECT_ROOT

CONVENTIONS = PROJECT_ROOT / "docs" / "conventions.md"
CITATION = re.compile(r"conventions\.md(?:#[\w-]+)?\]?\)? sec\. (\d+(?:\.\d+)?)(?:-(\d+))?")


def _tracked_text_files() -> list:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the list of tracked files is unknown")
    keep = (".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".cfg")
    return [PROJECT_ROOT / f for f in out.stdout.splitlines() if f.endswith(keep) and (PROJECT_ROOT / f).is_file()]


def _sections(text: str) -> set[str]:
    """Section numbers of the page's headings: '## 6. Contracts' -> 6, '### 6.2 Estimator' -> 6.2."""
    return {m.group(1) for m in re.finditer(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", text, flags=re.M)}


def slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_no_reference_to_a_file_outside_the_repository():
    hits = [f"{p.relative_to(PROJECT_ROOT)}" for p in _tracked_text_files()
            if p.name != "test_docs_references.py" and "DESIGN.md" in p.read_text(encoding="utf-8", errors="replace")]
    assert hits == [], "cite docs/conventions.md (sec. N) instead"


def test_every_citation_names_an_existing_section():
    sections = _sections(CONVENTIONS.read_text(encoding="utf-8"))
    assert {"2", "3", "4", "5", "6", "6.2"} <= sections
    cited = 0
    for path in _tracked_text_files():
        for m in CITATION.finditer(path.read_text(encoding="utf-8", errors="replace")):
            cited += 1
            for number in filter(None, m.groups()):
                assert number in sections, f"{path.relative_to(PROJECT_ROOT)} cites conventions.md sec. {number}"
    assert cited >= 20


def test_slug_matches_github():
    assert slug("2. Frames") == "2-frames"
    assert slug("Locked versions and the leaderboard's precision") == "locked-versions-and-the-leaderboards-precision"
    assert slug("The HMM family: exact and fast") == "the-hmm-family-exact-and-fast"


def test_every_relative_link_resolves():
    pages = [PROJECT_ROOT / "README.md", *sorted((PROJECT_ROOT / "docs").rglob("*.md"))]
    broken = []
    for page in pages:
        text = page.read_text(encoding="utf-8")
        for m in re.finditer(r"\]\(([^)\s]+)\)", text):
            target = m.group(1)
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path) if path else page
            where = f"{page.relative_to(PROJECT_ROOT)} -> {target}"
            if not dest.exists():
                broken.append(where)
            elif anchor and dest.suffix == ".md":
                headings = re.findall(r"^#+ (.+)$", dest.read_text(encoding="utf-8"), flags=re.M)
                if anchor not in {slug(h) for h in headings}:
                    broken.append(where + " (no such heading)")
    assert broken == []
