"""docs/architecture.md stays true: the layers import only what its graph allows, each file and
function its tables name exists, and its sequence diagram is the one its kept trace gives."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
sys.path.insert(0, str(ROOT / "docs"))

import make_sequence_diagram as diagram  # noqa: E402  (docs/ is no package)

# The rendering ontology's terms that are also the render core's model (one class per concept).
MODEL = ("magarro.ontology.rendering", "magarro.ontology.rectangle", "magarro.ontology.baseline",
         "magarro.ontology.language")
# Of `magarro.*`, what each layer may import (prefixes of module names); agents/ may import all.
ALLOWED = {
    "platform": ("magarro.platform", "magarro.ontology.language",
                 "magarro.ontology.agent_management", "magarro.ontology.errors"),
    "ontology": ("magarro.ontology",),
    "render": ("magarro.render", "magarro.scenes") + MODEL,
    "scenes": ("magarro.scenes", "magarro.render") + MODEL,
    "rules": ("magarro.rules", "magarro.ontology.baseline"),
}
# Third-party cores and the layers that may import them.
CONFINED = {"spade": {"platform"}, "skfuzzy": {"rules"},
            "mitsuba": {"render", "scenes", "agents"}, "drjit": {"render", "scenes", "agents"}}


def _imports(path: Path):
    """(line, module) of every import in the file, also those inside functions."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                yield node.lineno, f"{node.module}.{alias.name}" \
                    if node.module in ("magarro", "magarro.ontology") else node.module


def _files(layer: str):
    return sorted((ROOT / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer__imports_only_what_the_graph_allows(layer):
    wrong = [f"{path.relative_to(ROOT)}:{line}: {module}"
             for path in _files(layer) for line, module in _imports(path)
             if module.startswith("magarro.") and not module.startswith(ALLOWED[layer])]
    assert not wrong, f"{layer}/ may import only {ALLOWED[layer]}:\n" + "\n".join(wrong)


def test_third_party_cores__imported_only_in_their_layers():
    wrong = []
    for layer in ("platform", "ontology", "render", "scenes", "rules", "agents"):
        for path in _files(layer):
            for line, module in _imports(path):
                top = module.split(".")[0]
                if top in CONFINED and layer not in CONFINED[top]:
                    wrong.append(f"{path.relative_to(ROOT)}:{line}: {module}")
    assert not wrong, "\n".join(wrong)


def _defined(path: Path) -> set[str]:
    """Names of the file's classes, functions and methods, as `name` and `Class.name`."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        if isinstance(node, ast.ClassDef):
            names |= {f"{node.name}.{item.name}" for item in node.body
                      if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef))}
    return names


def test_architecture_doc__every_file_it_names_exists():
    named = set(re.findall(r"`((?:agents|platform|ontology|render|rules|scenes|docs|tests)/"
                           r"[\w/.-]*\w)`", DOC.read_text()))
    assert len(named) > 40
    missing = sorted(n for n in named if not (ROOT / n).exists())
    assert not missing, missing


def test_architecture_doc__every_function_it_names_is_defined_in_its_file():
    pairs = re.findall(r"`([\w/]+\.py)` `([A-Za-z_][\w.]*)`", DOC.read_text())
    assert len(pairs) > 40
    missing = [f"{path} {name}" for path, name in pairs if name not in _defined(ROOT / path)]
    assert not missing, "moved or renamed: update the walk\n" + "\n".join(missing)


def test_sequence_diagram__is_the_one_the_kept_trace_gives():
    drawn = diagram.in_document(DOC.read_text())
    assert drawn == diagram.mermaid(diagram.arrows(diagram.read(diagram.KEPT))), \
        "run docs/make_sequence_diagram.py on a fresh trace (see its docstring)"


def _numbers(text: str) -> set[int]:
    found = set()
    for part in text.split(","):
        low, _, high = part.strip().partition("-")
        found |= set(range(int(low), int(high or low) + 1))
    return found


def test_walk__each_arrow_number_names_a_message_it_draws():
    # | 27 | ... | [36] `cfp` `call-for-bids` |: arrow 36 is a cfp of a call-for-bids
    arrows = diagram.parse(diagram.in_document(DOC.read_text()))
    rows = [line for line in DOC.read_text().splitlines() if re.match(r"^\| \d+ \|", line)]
    checked = 0
    for row in rows:
        message = row.rstrip("|").rsplit("|", 1)[1]
        match = re.match(r"\s*\[([\d, -]+)\]", message)
        if not match:
            continue
        drawn = [arrows[n - 1] for n in _numbers(match[1])]
        for word in re.findall(r"`([a-z-]+)`", message):
            assert any(word in (a.term, a.performative) for a in drawn), (row, word)
            checked += 1
    assert checked > 20


def test_diagram_arrows__a_fresh_run_may_add_only_timing_dependent_ones():
    drawn = diagram.parse(diagram.in_document(DOC.read_text()))
    refused = diagram.Arrow("master", "render", "reject-proposal", "bid")
    heartbeat = diagram.Arrow("render", "ams", "request", "modify")
    missing, new = diagram.compare(drawn, [*drawn, refused])
    assert (missing, new) == ([], [])
    missing, new = diagram.compare([a for a in drawn if a != heartbeat], drawn)
    assert (missing, new) == ([], [])
    extra = diagram.Arrow("master", "render", "request", "a-new-term")
    assert diagram.compare(drawn, [*drawn, extra]) == ([], [extra])
    assert diagram.compare([*drawn, extra], drawn) == ([extra], [])
