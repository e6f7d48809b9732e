"""IEC 61131-7 FCL export: the text read back (by a small reader here) is the same rule set."""

import re

import numpy as np

import pytest

from magarro.rules.fcl import to_fcl


def read_fcl(text: str) -> dict:
    """A minimal FCL reader for what the exporter writes: terms, defaults, rules."""
    text = re.sub(r"\(\*.*?\*\)", "", text, flags=re.S)
    blocks = {}
    for kind, name, body in re.findall(r"(FUZZIFY|DEFUZZIFY) (\w+)\n(.*?)END_\1", text, re.S):
        terms = {}
        for label, points in re.findall(r"TERM (\w+) := (.*?);", body):
            terms[label] = [tuple(map(float, p.split(","))) for p in re.findall(r"\(([^)]*)\)", points)]
        default = re.search(r"DEFAULT := ([^;]+);", body)
        blocks[name] = {"kind": kind, "terms": terms,
                        "default": float(default.group(1)) if default else None}
    rules = []
    for number, condition, conclusion in re.findall(r"RULE (\d+) : IF (.*?) THEN (.*?);", text):
        clauses = []
        for part in re.split(r" AND ", re.sub(r"\(([^)]*)\)", lambda m: m.group(1).replace(" AND ", "&"), condition)):
            labels = re.findall(r"(\w+) IS (\w+)", part)
            assert len({v for v, _ in labels}) == 1, part  # an OR only over one variable
            clauses.append((labels[0][0], tuple(label for _, label in labels)))
        rules.append((int(number), tuple(clauses), tuple(re.findall(r"(\w+) IS (\w+)", conclusion))))
    assert text.count("FUNCTION_BLOCK") == 2 and "END_RULEBLOCK" in text
    return {"blocks": blocks, "rules": rules}


@pytest.fixture(scope="module")
def exported(engine):
    return read_fcl(to_fcl(engine.rule_set))


def test_fcl__every_term__same_membership_function_as_the_trapezoid(engine, exported):
    # FCL points are a piecewise-linear function, constant beyond its first and last point
    for variable in engine.rule_set.inputs + engine.rule_set.outputs:
        block = exported["blocks"][variable.name]
        assert block["kind"] == ("FUZZIFY" if variable.kind == "input" else "DEFUZZIFY")
        assert list(block["terms"]) == list(variable.labels)
        xs = np.unique(np.concatenate([np.linspace(variable.low, variable.high, 997),
                                       [p for t in variable.terms for p in t.shape.points]]))
        for term in variable.terms:
            px, py = zip(*block["terms"][term.label])
            assert np.all(np.diff(px) > 0), term.label
            fcl = np.interp(xs, px, py)
            assert fcl == pytest.approx([term.shape.membership(x) for x in xs], abs=1e-9)


def test_fcl__triangle_and_shoulder__corners_not_repeated(exported):
    assert exported["blocks"]["Op"]["terms"]["N"] == [(1.0, 0.0), (2.0, 1.0), (3.0, 0.0)]
    assert exported["blocks"]["C"]["terms"]["VS"] == [(0.0, 1.0), (0.05, 1.0), (0.15, 0.0)]


def test_fcl__every_rule__same_clauses_and_conclusions_in_file_order(engine, exported):
    assert len(exported["rules"]) == 28
    for number, (rule, (n, clauses, conclusions)) in enumerate(zip(engine.rule_set.rules,
                                                                   exported["rules"]), start=1):
        assert n == number
        assert clauses == tuple((c.variable, c.labels) for c in rule.when), rule.id
        assert conclusions == tuple((c.variable, c.label) for c in rule.then), rule.id


def test_fcl__defaults__centroid_of_the_declared_label(engine, exported):
    for variable in engine.rule_set.outputs:
        expected = variable.term(variable.default).shape.centroid()
        assert exported["blocks"][variable.name]["default"] == pytest.approx(expected, abs=1e-11)


def test_fcl__mamdani_operators_and_cog_declared(engine):
    text = to_fcl(engine.rule_set)
    assert "AND : MIN;" in text and "ACCU : MAX;" in text and text.count("METHOD : COG;") == 3
    assert "(* R1: the paper's R1" in text
