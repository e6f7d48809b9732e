"""The shipped path-tracing rule set: the expert's situations give the expected labels."""

import numpy as np
import pytest

from magarro.rules.expert import OPTIMISATION_LEVELS, PATHTRACING_RULES, TaskSituation
from magarro.rules.rule_file import load_rule_set

TILE = 128 * 128  # a normal-sized task
RULE_SET = load_rule_set(PATHTRACING_RULES)


def inputs(complexity, difference, size, level):
    return TaskSituation(complexity=complexity, neighbour_difference=difference, size_px=size,
                         optimisation=level).inputs()


def test_rule_set__has_28_rules_with_reasons_including_the_papers_r1_and_r22():
    assert len(RULE_SET.rules) == 28 and all(rule.reason for rule in RULE_SET.rules)
    rules = {rule.id: str(rule) for rule in RULE_SET.rules}
    assert rules["R1"] == "R1: IF C IS {B,VB} AND S IS {B,N} AND Op IS VB THEN Ls IS VS AND Rl IS VS"
    assert rules["R22"] == "R22: IF Nd IS VB THEN Ibs IS VB"


# situation -> expected label per output
SITUATIONS = [
    ("complex glass region at Op=VB", (0.9, 0.02, TILE, "VB"), {"Rl": "VS", "Ls": "VS", "Ibs": "VS"}),
    ("complex glass region at Op=N", (0.9, 0.02, TILE, "N"), {"Rl": "B", "Ls": "S", "Ibs": "VS"}),
    ("small glass task at Op=VB", (0.9, 0.02, 16 * 16, "VB"), {"Rl": "S", "Ls": "S"}),
    ("glass against very different neighbours at Op=VB", (0.9, 0.9, TILE, "VB"),
     {"Rl": "S", "Ls": "S", "Ibs": "VB"}),
    ("flat wall at Op=N", (0.03, 0.02, TILE, "N"), {"Rl": "S", "Ls": "B", "Ibs": "VS"}),
    ("big flat floor at Op=VB", (0.03, 0.02, 512 * 512, "VB"), {"Rl": "VS", "Ls": "N"}),
    ("strong neighbour difference at Op=N", (0.3, 0.95, TILE, "N"), {"Ibs": "VB"}),
    ("moderate neighbour difference at Op=N", (0.3, 0.4, TILE, "N"), {"Ibs": "N"}),
    ("mixed zone at Op=B", (0.4, 0.4, 64 * 64, "B"), {"Rl": "N", "Ls": "S", "Ibs": "N"}),
    ("complex zone at Op=S", (0.6, 0.02, TILE, "S"), {"Rl": "VB", "Ls": "B"}),
    ("anything at Op=VS", (0.6, 0.5, TILE, "VS"), {"Rl": "VB", "Ls": "VB"}),
]


@pytest.mark.parametrize("situation, given, expected", SITUATIONS, ids=[s[0] for s in SITUATIONS])
def test_situation__expected_labels(engine, situation, given, expected):
    result = engine.evaluate(inputs(*given))
    assert {name: result.label(name) for name in expected} == expected, result.fired
    assert result.defaulted == () and result.clipped == ()


def test_paper_r1__fires_fully_for_its_situation(engine):
    result = engine.evaluate(inputs(0.9, 0.02, TILE, "VB"))
    assert result.fired[0] == ("R1", 1.0)


def test_op_vs__every_situation__depth_and_samples_stay_at_vb(engine):
    rng = np.random.default_rng(3)
    rows = [inputs(float(rng.uniform()), float(rng.uniform()), float(rng.uniform(1, 2e5)), "VS")
            for _ in range(300)]
    for result in engine.evaluate_many(rows):
        assert result.label("Rl") == "VB" and result.label("Ls") == "VB", result.inputs


@pytest.mark.parametrize("level_index", range(len(OPTIMISATION_LEVELS) - 1))
def test_samples__complex_big_task__never_grow_with_the_optimisation_level(engine, level_index):
    lower, higher = OPTIMISATION_LEVELS[level_index], OPTIMISATION_LEVELS[level_index + 1]
    for complexity in (0.6, 0.8, 1.0):
        a = engine.evaluate(inputs(complexity, 0.1, TILE, lower)).output("Ls")
        b = engine.evaluate(inputs(complexity, 0.1, TILE, higher)).output("Ls")
        assert b <= a + 1e-12, (complexity, lower, higher)


def test_band__grows_with_neighbour_difference_in_every_situation(engine):
    # Ibs is non-decreasing in Nd, for a grid over the other three inputs (one batch)
    # (C and S at cores and at overlaps of their labels; Op at every half level)
    differences = np.linspace(0.0, 1.0, 61)
    others = [(c, s, o) for c in (0.0, 0.1, 0.3, 0.5, 0.7, 0.9)
              for s in (1.0, 2048.0, 40000.0, 1e6) for o in np.linspace(0.0, 4.0, 9)]
    rows = [{"C": c, "Nd": d, "S": s, "Op": o} for c, s, o in others for d in differences]
    band = np.array([r.output("Ibs") for r in engine.evaluate_many(rows)])
    band = band.reshape(len(others), len(differences))
    worst = np.diff(band, axis=1).min(axis=1)
    assert worst.min() >= -1e-9, others[int(worst.argmin())]
    assert band[:, 0].max() < 0.1 and band[:, -1].min() > 0.7


def test_every_rule__fires_fully_somewhere(engine):
    # no dead rule: each rule reaches degree 1 at the core of its labels
    grid = [{"C": c, "Nd": d, "S": s, "Op": o} for c in (0.0, 0.2, 0.4, 0.6, 0.9)
            for d in (0.0, 0.2, 0.4, 0.6, 0.9) for s in (1.0, 8192.0, 1e6) for o in range(5)]
    fully = {rule_id for r in engine.evaluate_many(grid) for rule_id, x in r.fired if x == 1.0}
    assert fully == {rule.id for rule in RULE_SET.rules}
