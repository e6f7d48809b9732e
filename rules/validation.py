"""Load-time checks of a rule set: everything that would make an evaluation silently wrong.

scikit-fuzzy 0.5.0 checks none of this (docs/measured-facts.md#scikit-fuzzy-050): an unknown
label is a KeyError deep in a simulation, a gap in an input's coverage or an input combination
that no rule covers gives a missing output key at run time, and a vertical edge inside a universe
is sampled as a ramp. Here each is an error at load, naming the variable, term or rule (with
its line):

- names: duplicate variables, terms or rule ids; a rule that names an unknown variable or label,
  uses an input twice, or concludes an output twice; an output no rule concludes; a bad default;
- trapezoids: a <= b <= c <= d, inside the universe, of positive width, no vertical edge inside
  the universe (only a shoulder at its end may be vertical); an output's terms listed from
  smallest to biggest (render_settings maps outputs through their labels in that order);
- coverage: every point of an input's universe belongs to some term with degree > 0;
- firing: for every output, every point of the input space fires at least one rule concluding
  it. Membership functions are piecewise linear, so the set of terms with degree > 0 is constant
  on the open intervals between breakpoints; enumerating those sets (and the breakpoints
  themselves) per input and testing every combination is exact, not a sample.
"""

from __future__ import annotations

import itertools

import numpy as np

from magarro.rules.rule_file import RuleFileError, RuleSet, Variable

_EXAMPLES = 3  # unfired combinations shown per output


def validate(rule_set: RuleSet) -> None:
    """Raise RuleFileError listing every problem of the rule set; return None when it is sound."""
    problems: list[str] = []
    problems += _check_names(rule_set)
    for variable in rule_set.inputs + rule_set.outputs:
        problems += _check_terms(variable)
    if problems:  # the firing analysis needs sound names and shapes
        raise RuleFileError(rule_set.source, problems)
    for variable in rule_set.inputs:
        problems += _check_coverage(variable)
    if problems:
        raise RuleFileError(rule_set.source, problems)
    problems += _check_firing(rule_set)
    if problems:
        raise RuleFileError(rule_set.source, problems)


def _check_names(rule_set: RuleSet) -> list[str]:
    problems = []
    if not rule_set.inputs:
        problems.append("no input declared")
    if not rule_set.outputs:
        problems.append("no output declared")
    if not rule_set.rules:
        problems.append("no rule declared")
    seen: dict[str, int] = {}
    for variable in rule_set.inputs + rule_set.outputs:
        if variable.name in seen:
            problems.append(f"line {variable.line}: variable {variable.name} already declared "
                            f"on line {seen[variable.name]}")
        seen[variable.name] = variable.line
        labels: dict[str, int] = {}
        for term in variable.terms:
            if term.label in labels:
                problems.append(f"line {term.line}: {variable.name} term {term.label} already "
                                f"declared on line {labels[term.label]}")
            labels[term.label] = term.line
        if not variable.terms:
            problems.append(f"line {variable.line}: {variable.kind} {variable.name} has no terms")
        if variable.kind == "output":
            if variable.default is None:
                problems.append(f"line {variable.line}: output {variable.name} needs "
                                f"'default LABEL' (used when no rule fires)")
            elif variable.default not in labels:
                problems.append(f"line {variable.line}: output {variable.name}: default "
                                f"{variable.default} is not one of its terms")
    inputs = {v.name: v for v in rule_set.inputs}
    outputs = {v.name: v for v in rule_set.outputs}
    ids: dict[str, int] = {}
    concluded: set[str] = set()
    for rule in rule_set.rules:
        where = f"line {rule.line}: rule {rule.id}"
        if rule.id in ids:
            problems.append(f"{where}: id already used on line {ids[rule.id]}")
        ids[rule.id] = rule.line
        used: set[str] = set()
        for clause in rule.when:
            if clause.variable in outputs:
                problems.append(f"{where}: {clause.variable} is an output, not an input")
                continue
            if clause.variable not in inputs:
                problems.append(f"{where}: unknown input {clause.variable}")
                continue
            if clause.variable in used:
                problems.append(f"{where}: input {clause.variable} appears twice")
            used.add(clause.variable)
            known = inputs[clause.variable].labels
            for label in clause.labels:
                if label not in known:
                    problems.append(f"{where}: {clause.variable} has no term {label} "
                                    f"(it has {', '.join(known)})")
        targets: set[str] = set()
        for conclusion in rule.then:
            if conclusion.variable in inputs:
                problems.append(f"{where}: {conclusion.variable} is an input, not an output")
                continue
            if conclusion.variable not in outputs:
                problems.append(f"{where}: unknown output {conclusion.variable}")
                continue
            if conclusion.variable in targets:
                problems.append(f"{where}: output {conclusion.variable} concluded twice")
            targets.add(conclusion.variable)
            concluded.add(conclusion.variable)
            known = outputs[conclusion.variable].labels
            if conclusion.label not in known:
                problems.append(f"{where}: {conclusion.variable} has no term {conclusion.label} "
                                f"(it has {', '.join(known)})")
    for name, variable in outputs.items():
        if name not in concluded and rule_set.rules:
            problems.append(f"line {variable.line}: no rule concludes output {name}")
    return problems


def _check_terms(variable: Variable) -> list[str]:
    problems = []
    low, high = variable.low, variable.high
    if not low < high:
        return [f"line {variable.line}: {variable.name}: universe [{low:g}, {high:g}] is empty"]
    for term in variable.terms:
        a, b, c, d = term.shape.points
        where = f"line {term.line}: {variable.name} term {term.label}"
        if not a <= b <= c <= d:
            problems.append(f"{where}: trapezoid {a:g} {b:g} {c:g} {d:g} is not ordered "
                            f"(need a <= b <= c <= d)")
            continue
        if a < low or d > high:
            problems.append(f"{where}: trapezoid {a:g}..{d:g} leaves the universe "
                            f"[{low:g}, {high:g}]")
            continue
        if d == a:
            problems.append(f"{where}: trapezoid has zero width")
            continue
        if a == b and a > low:
            problems.append(f"{where}: vertical left edge at {a:g} inside the universe")
        if c == d and d < high:
            problems.append(f"{where}: vertical right edge at {d:g} inside the universe")
    if variable.kind == "output" and not problems:
        # render_settings maps an output through its labels in file order: it must be ascending
        for before, after in zip(variable.terms, variable.terms[1:]):
            if not before.shape.centroid() < after.shape.centroid():
                problems.append(f"line {after.line}: output {variable.name} term {after.label} "
                                f"(centre {after.shape.centroid():g}) must lie above "
                                f"{before.label} (centre {before.shape.centroid():g}): list "
                                f"output terms from smallest to biggest")
    return problems


def _sample_points(variable: Variable) -> list[float]:
    """Breakpoints and the midpoints between them: one point per region of constant support."""
    points = {variable.low, variable.high}
    for term in variable.terms:
        points.update(p for p in term.shape.points if variable.low <= p <= variable.high)
    ordered = sorted(points)
    mids = [0.5 * (x + y) for x, y in zip(ordered, ordered[1:])]
    return sorted(ordered + mids)


def _check_coverage(variable: Variable) -> list[str]:
    runs: list[list[float]] = []  # consecutive sample points where every term is 0
    previous_empty = False
    for x in _sample_points(variable):
        empty = all(term.shape.membership(x) <= 0.0 for term in variable.terms)
        if empty and previous_empty:
            runs[-1][1] = x
        elif empty:
            runs.append([x, x])
        previous_empty = empty
    return [f"line {variable.line}: input {variable.name}: no term covers "
            + (f"{left:g}" if left == right else f"[{left:g}, {right:g}]") for left, right in runs]


def _support_sets(variable: Variable) -> list[tuple[frozenset[str], float]]:
    """Distinct sets of labels with degree > 0, each with one point where it holds."""
    found: dict[frozenset[str], float] = {}
    for x in _sample_points(variable):
        labels = frozenset(t.label for t in variable.terms if t.shape.membership(x) > 0.0)
        found.setdefault(labels, x)
    return list(found.items())


def _check_firing(rule_set: RuleSet) -> list[str]:
    problems = []
    supports = [_support_sets(v) for v in rule_set.inputs]
    shape = tuple(len(s) for s in supports)
    for output in rule_set.outputs:
        rules = [r for r in rule_set.rules if any(c.variable == output.name for c in r.then)]
        fired = np.zeros(shape, dtype=bool)
        for rule in rules:
            clauses = {c.variable: set(c.labels) for c in rule.when}
            match = np.ones(shape, dtype=bool)
            for axis, (variable, sets) in enumerate(zip(rule_set.inputs, supports)):
                wanted = clauses.get(variable.name)
                if wanted is None:
                    continue
                hits = np.array([bool(wanted & labels) for labels, _ in sets])
                match &= hits.reshape([-1 if i == axis else 1 for i in range(len(shape))])
            fired |= match
        holes = np.argwhere(~fired)
        if len(holes) == 0:
            continue
        examples = []
        for index in itertools.islice(holes, _EXAMPLES):
            parts = []
            for variable, sets, k in zip(rule_set.inputs, supports, index):
                labels, x = sets[k]
                ordered = [t for t in variable.labels if t in labels]
                parts.append(f"{variable.name}={x:g} ({'/'.join(ordered)})")
            examples.append(", ".join(parts))
        problems.append(f"line {output.line}: output {output.name} is left unfired by "
                        f"{len(holes)} input region(s), e.g. " + "; ".join(examples))
    return problems
