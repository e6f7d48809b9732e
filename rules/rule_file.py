"""Rule files: the data model of a fuzzy rule set and the parser of its text format.

A rule file is plain text that an expert edits; `#` starts a comment anywhere. Three kinds of
block, each a header line followed by indented lines:

    input C 0 1 : complexity/size ratio of the task (its mean importance, normalised)
      VS  0     0     0.05  0.15
      S   0.05  0.15  0.25  0.35

    output Ls 0 1 default VB : light samples (fraction of the scene's samples per pixel)
      VS  0     0     0.05  0.2

    rule R1: IF C IS {B,VB} AND S IS {B,N} AND Op IS VB THEN Ls IS VS AND Rl IS VS
      because: big, expensive zones at the highest optimisation ...

`input NAME LOW HIGH : description` declares an antecedent and its universe; `output` a
consequent, with the label used when no rule fires (`default LABEL`). Each indented line below
is a term: a label and its trapezoid `a b c d` (a <= b <= c <= d; membership rises on [a, b], is
1 on [b, c], falls on [c, d]). A rule's antecedent is a conjunction (AND) of clauses `VAR IS
LABEL` or `VAR IS {L1,L2}` (the set is an OR over labels of one variable), its consequent a
conjunction of `VAR IS LABEL`; there is no free mixing of AND and OR, so no precedence to get
wrong. Every rule needs a `because:` line: the expert's one-line reason.

This module only turns text into values and reports syntax errors with their line; what the
values mean together (known names, ordered trapezoids, coverage) is checked by
`magarro.rules.validation`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path


class RuleFileError(ValueError):
    """A rule file that cannot be used; `problems` lists every one found, each with its place."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = tuple(problems)
        super().__init__(f"{source}: " + "; ".join(problems) if len(problems) == 1 else
                         f"{source}: {len(problems)} problems:\n  " + "\n  ".join(problems))


@dataclass(frozen=True, kw_only=True)
class Trapezoid:
    """Membership 0 below a, rising to 1 at b, 1 up to c, falling to 0 at d."""

    a: float
    b: float
    c: float
    d: float

    @property
    def points(self) -> tuple[float, float, float, float]:
        return (self.a, self.b, self.c, self.d)

    def membership(self, x: float) -> float:
        if x < self.a or x > self.d:
            return 0.0
        if x < self.b:
            return (x - self.a) / (self.b - self.a)
        if x <= self.c:
            return 1.0
        if x < self.d:
            return (self.d - x) / (self.d - self.c)
        return 1.0 if self.c == self.d else 0.0

    def centroid(self) -> float:
        """Centre of gravity of the whole trapezoid (the crisp value of its label alone)."""
        a, b, c, d = self.points
        if d == a:
            return a
        # Split into rising triangle, plateau, falling triangle.
        parts = ((0.5 * (b - a), a + 2.0 * (b - a) / 3.0), (c - b, 0.5 * (b + c)),
                 (0.5 * (d - c), c + (d - c) / 3.0))
        area = sum(w for w, _ in parts)
        return sum(w * x for w, x in parts) / area


@dataclass(frozen=True, kw_only=True)
class FuzzyTerm:
    """One label of a linguistic variable and its trapezoid (not an ontology term)."""

    label: str
    shape: Trapezoid
    line: int


@dataclass(frozen=True, kw_only=True)
class Variable:
    """A linguistic variable: its universe [low, high] and its terms, in file order."""

    name: str
    kind: str  # "input" or "output"
    low: float
    high: float
    terms: tuple[FuzzyTerm, ...]
    description: str
    line: int
    default: str | None = None  # outputs only: the label used when no rule fires

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(term.label for term in self.terms)

    def term(self, label: str) -> FuzzyTerm:
        for term in self.terms:
            if term.label == label:
                return term
        raise KeyError(f"{self.name} has no term {label!r} (it has {', '.join(self.labels)})")


@dataclass(frozen=True, kw_only=True)
class Clause:
    """`variable IS {labels}`: true to the degree of the best of its labels."""

    variable: str
    labels: tuple[str, ...]

    def __str__(self) -> str:
        if len(self.labels) == 1:
            return f"{self.variable} IS {self.labels[0]}"
        return f"{self.variable} IS {{{','.join(self.labels)}}}"


@dataclass(frozen=True, kw_only=True)
class Conclusion:
    variable: str
    label: str

    def __str__(self) -> str:
        return f"{self.variable} IS {self.label}"


@dataclass(frozen=True, kw_only=True)
class Rule:
    id: str
    when: tuple[Clause, ...]
    then: tuple[Conclusion, ...]
    reason: str
    line: int

    def __str__(self) -> str:
        return (f"{self.id}: IF {' AND '.join(map(str, self.when))} "
                f"THEN {' AND '.join(map(str, self.then))}")


@dataclass(frozen=True, kw_only=True)
class RuleSet:
    """A parsed rule file. Build it with `load_rule_set`, which also validates it."""

    name: str
    source: str
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    rules: tuple[Rule, ...]

    def variable(self, name: str) -> Variable:
        for variable in self.inputs + self.outputs:
            if variable.name == name:
                return variable
        raise KeyError(f"rule set {self.name!r} has no variable {name!r}")

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.outputs)


_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_VARIABLE_HEADER = re.compile(
    rf"^(input|output)\s+({_NAME})\s+(\S+)\s+(\S+)(?:\s+default\s+({_NAME}))?\s*(?::\s*(.*))?$")
_TERM = re.compile(rf"^({_NAME})\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)$")
_RULE_HEADER = re.compile(rf"^rule\s+({_NAME})\s*:\s*IF\s+(.+?)\s+THEN\s+(.+)$")
_CLAUSE = re.compile(rf"^({_NAME})\s+IS\s+(?:\{{([^}}]*)\}}|({_NAME}))$")
_BECAUSE = re.compile(r"^because\s*:\s*(.*)$")


def load_rule_set(path: str | Path) -> RuleSet:
    """Read, parse and validate a rule file; raises RuleFileError naming every problem."""
    from magarro.rules.validation import validate

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise RuleFileError(str(path), [f"cannot read: {error}"]) from None
    rule_set = parse_rule_set(text, source=str(path), name=path.stem)
    validate(rule_set)
    return rule_set


def parse_rule_set(text: str, *, source: str = "<text>", name: str = "rules") -> RuleSet:
    """Parse the text format (syntax only); see `load_rule_set` for parse + validate."""
    problems: list[str] = []
    inputs: list[Variable] = []
    outputs: list[Variable] = []
    rules: list[Rule] = []
    block: dict | None = None  # the open header and what its indented lines added

    def close_block() -> None:
        if block is None:
            return
        if block["kind"] == "rule":
            if block["reason"] is None:
                problems.append(f"line {block['line']}: rule {block['id']} has no 'because:' line")
            rules.append(Rule(id=block["id"], when=block["when"], then=block["then"],
                              reason=block["reason"] or "", line=block["line"]))
        else:
            variable = Variable(name=block["name"], kind=block["kind"], low=block["low"],
                                high=block["high"], terms=tuple(block["terms"]),
                                description=block["description"], line=block["line"],
                                default=block["default"])
            (inputs if block["kind"] == "input" else outputs).append(variable)

    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        indented = line[0].isspace()
        line = line.strip()
        if not indented:
            close_block()
            block = None
            if match := _VARIABLE_HEADER.match(line):
                kind, var_name, low, high, default, description = match.groups()
                bounds = _numbers([low, high], number, problems)
                if bounds is None:
                    continue
                if kind == "input" and default is not None:
                    problems.append(f"line {number}: input {var_name} cannot have a default")
                block = {"kind": kind, "name": var_name, "low": bounds[0], "high": bounds[1],
                         "default": default, "description": (description or "").strip(),
                         "terms": [], "line": number}
            elif match := _RULE_HEADER.match(line):
                rule_id, condition, conclusion = match.groups()
                when = _clauses(condition, number, rule_id, problems)
                then = _conclusions(conclusion, number, rule_id, problems)
                block = {"kind": "rule", "id": rule_id, "when": when, "then": then,
                         "reason": None, "line": number}
            else:
                problems.append(f"line {number}: cannot read {line!r} (expected 'input', "
                                f"'output' or 'rule ID: IF ... THEN ...')")
            continue
        if block is None:
            problems.append(f"line {number}: indented line {line!r} belongs to no block")
        elif block["kind"] == "rule":
            if match := _BECAUSE.match(line):
                if block["reason"] is not None:
                    problems.append(f"line {number}: rule {block['id']} has two reasons")
                elif not match.group(1).strip():
                    problems.append(f"line {number}: rule {block['id']} has an empty reason")
                else:
                    block["reason"] = match.group(1).strip()
            else:
                problems.append(f"line {number}: under rule {block['id']}, expected "
                                f"'because: ...', got {line!r}")
        elif match := _TERM.match(line):
            label, *numbers = match.groups()
            points = _numbers(numbers, number, problems)
            if points is not None:
                block["terms"].append(FuzzyTerm(label=label, shape=Trapezoid(
                    a=points[0], b=points[1], c=points[2], d=points[3]), line=number))
        else:
            problems.append(f"line {number}: under {block['kind']} {block['name']}, expected "
                            f"a term 'LABEL a b c d', got {line!r}")
    close_block()
    if problems:
        raise RuleFileError(source, problems)
    return RuleSet(name=name, source=source, inputs=tuple(inputs), outputs=tuple(outputs),
                   rules=tuple(rules))


def _numbers(words: list[str], number: int, problems: list[str]) -> list[float] | None:
    values = []
    for word in words:
        try:
            value = float(word)
        except ValueError:
            problems.append(f"line {number}: {word!r} is not a number")
            return None
        if not math.isfinite(value):
            problems.append(f"line {number}: {word!r} is not a finite number")
            return None
        values.append(value)
    return values


def _clauses(text: str, number: int, rule_id: str, problems: list[str]) -> tuple[Clause, ...]:
    clauses = []
    for part in re.split(r"\s+AND\s+", text):
        part = part.strip()
        if re.search(r"\b(OR|NOT)\b", part):
            problems.append(f"line {number}: rule {rule_id}: {part!r}: use a set "
                            f"'VAR IS {{A,B}}' instead of OR/NOT")
            continue
        match = _CLAUSE.match(part)
        if match is None:
            problems.append(f"line {number}: rule {rule_id}: cannot read clause {part!r} "
                            f"(expected 'VAR IS LABEL' or 'VAR IS {{L1,L2}}')")
            continue
        variable, label_set, label = match.groups()
        labels = tuple(x.strip() for x in label_set.split(",")) if label_set is not None \
            else (label,)
        if not all(re.fullmatch(_NAME, x) for x in labels):
            problems.append(f"line {number}: rule {rule_id}: bad label set in {part!r}")
            continue
        clauses.append(Clause(variable=variable, labels=labels))
    return tuple(clauses)


def _conclusions(text: str, number: int, rule_id: str,
                 problems: list[str]) -> tuple[Conclusion, ...]:
    conclusions = []
    for part in re.split(r"\s+AND\s+", text):
        match = re.fullmatch(rf"({_NAME})\s+IS\s+({_NAME})", part.strip())
        if match is None:
            problems.append(f"line {number}: rule {rule_id}: cannot read conclusion "
                            f"{part.strip()!r} (expected 'VAR IS LABEL')")
            continue
        conclusions.append(Conclusion(variable=match.group(1), label=match.group(2)))
    return tuple(conclusions)
