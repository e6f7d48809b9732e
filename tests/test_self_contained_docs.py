"""The repository explains itself: no code, comment or document cites a design or style document
that is not in it, and every `docs/NAME.md#section` pointer names a file and a heading that exist.

The facts such references used to point to live in docs/measured-facts.md; a comment points
to one of its sections (`docs/measured-facts.md#xmpp-servers`) or states the fact itself."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".toml", ".cfg", ".txt", ".html", ".rules", ".fcl", ".sh", ""}

# "DESIGN section 6", "STYLE 8", "DESIGN.md", "(DESIGN)", "DESIGN, measured": the upper-case
# names of the two documents the project was started from, which never were in the repository.
OUTSIDE = re.compile(r"\b(DESIGN|STYLE)(\.md\b|\s+(section\s+)?\d|\b(?=[),:;]))")
POINTER = re.compile(r"docs/([\w.-]+\.md)(?:\n\s*#\s*|#)([a-z0-9-]+)")
THIS_FILE = Path(__file__).resolve()


def _tracked() -> list[Path]:
    names = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    return [ROOT / n for n in names
            if (ROOT / n).is_file() and Path(n).suffix in TEXT_SUFFIXES and ROOT / n != THIS_FILE]


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces to -."""
    text = re.sub(r"[^\w\s-]", "", heading.strip().lower())
    return re.sub(r"\s", "-", text)


def _anchors(doc: Path) -> set[str]:
    return {_slug(line.lstrip("#")) for line in doc.read_text().splitlines()
            if line.startswith("#")}


def test_slug__headings__as_github_anchors():
    assert _slug("Mitsuba 3.9.1 and drjit 1.5.0") == "mitsuba-391-and-drjit-150"
    assert _slug("Other hosts (docs/multi-host.md)") == "other-hosts-docsmulti-hostmd"


def test_outside_pattern__finds_each_form_it_must_refuse():
    for cited in ("DESIGN section 6", "(STYLE 8)", "see DESIGN.md", "(DESIGN)", "DESIGN, measured",
                  "STYLE.md", "DESIGN 3"):
        assert OUTSIDE.search(cited), cited
    for fine in ("DESIGNER", "a design section", "STYLESHEET"):
        assert not OUTSIDE.search(fine), fine


def test_repository__cites_no_document_outside_it():
    found = [f"{path.relative_to(ROOT)}:{number}: {line.strip()}"
             for path in _tracked()
             for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
             if OUTSIDE.search(line)]
    assert not found, "cite the fact or docs/measured-facts.md#section instead:\n" + \
        "\n".join(found)


def test_repository__docs_section_pointers_name_existing_headings():
    anchors: dict[str, set[str]] = {}
    broken = []
    for path in _tracked():
        for match in POINTER.finditer(path.read_text(errors="replace")):
            doc, anchor = ROOT / "docs" / match.group(1), match.group(2)
            if doc not in anchors:
                anchors[doc] = _anchors(doc) if doc.is_file() else set()
            if anchor not in anchors[doc]:
                broken.append(f"{path.relative_to(ROOT)}: docs/{match.group(1)}#{anchor}")
    assert not broken, "no such file or heading:\n" + "\n".join(broken)
