"""Export of a rule set to IEC 61131-7 Fuzzy Control Language, for other fuzzy tools.

The mapping is direct: inputs become FUZZIFY blocks, outputs DEFUZZIFY blocks (centre of gravity,
the range, and the default value used when no rule fires: the centroid of the declared default
label), and the rules one RULEBLOCK with AND = MIN, ACT = MIN, ACCU = MAX (Mamdani, as the
engine). A clause over a set of labels becomes a parenthesised OR. Trapezoids are written as
their corner points, with repeated corners (shoulders, triangles) written once. Rule ids and
reasons travel as comments; FCL rule numbers are the rules' positions in the file.
"""

from __future__ import annotations

from magarro.rules.rule_file import Clause, FuzzyTerm, RuleSet, Variable


def to_fcl(rule_set: RuleSet) -> str:
    lines = [f"(* {rule_set.name}: exported by magarro from {rule_set.source} *)",
             f"FUNCTION_BLOCK {_identifier(rule_set.name)}", "", "VAR_INPUT"]
    lines += [f"    {v.name} : REAL; (* RANGE({_num(v.low)} .. {_num(v.high)}) {_comment(v.description)} *)"
              for v in rule_set.inputs]
    lines += ["END_VAR", "", "VAR_OUTPUT"]
    lines += [f"    {v.name} : REAL; (* RANGE({_num(v.low)} .. {_num(v.high)}) {_comment(v.description)} *)"
              for v in rule_set.outputs]
    lines += ["END_VAR", ""]
    for variable in rule_set.inputs:
        lines += [f"FUZZIFY {variable.name}"] + _terms(variable) + ["END_FUZZIFY", ""]
    for variable in rule_set.outputs:
        default = variable.term(variable.default).shape.centroid()
        lines += [f"DEFUZZIFY {variable.name}"] + _terms(variable) + [
            "    METHOD : COG;",
            f"    DEFAULT := {_num(default)}; (* centroid of {variable.default}: no rule fired *)",
            f"    RANGE := ({_num(variable.low)} .. {_num(variable.high)});",
            "END_DEFUZZIFY", ""]
    lines += ["RULEBLOCK rules", "    AND : MIN;", "    ACT : MIN;", "    ACCU : MAX;"]
    for number, rule in enumerate(rule_set.rules, start=1):
        condition = " AND ".join(_condition(clause, len(rule.when) > 1) for clause in rule.when)
        conclusion = ", ".join(f"{c.variable} IS {c.label}" for c in rule.then)
        lines.append(f"    (* {rule.id}: {_comment(rule.reason)} *)")
        lines.append(f"    RULE {number} : IF {condition} THEN {conclusion};")
    lines += ["END_RULEBLOCK", "", "END_FUNCTION_BLOCK", ""]
    return "\n".join(lines)


def _terms(variable: Variable) -> list[str]:
    return [f"    TERM {term.label} := {_points(term)};" for term in variable.terms]


def _points(term: FuzzyTerm) -> str:
    a, b, c, d = term.shape.points
    corners = [(a, 0.0 if a < b else 1.0), (b, 1.0), (c, 1.0), (d, 0.0 if c < d else 1.0)]
    kept: list[tuple[float, float]] = []
    for x, y in corners:
        if kept and kept[-1][0] == x:
            kept[-1] = (x, max(kept[-1][1], y))
        else:
            kept.append((x, y))
    return " ".join(f"({_num(x)}, {_num(y)})" for x, y in kept)


def _condition(clause: Clause, parenthesise: bool) -> str:
    text = " OR ".join(f"{clause.variable} IS {label}" for label in clause.labels)
    return f"({text})" if len(clause.labels) > 1 and parenthesise else text


def _num(x: float) -> str:
    return f"{float(x):.12g}"


def _comment(text: str) -> str:
    return text.replace("(*", "( *").replace("*)", "* )")


def _identifier(name: str) -> str:
    cleaned = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)
    return cleaned if cleaned and not cleaned[0].isdigit() else f"rules_{cleaned}"
