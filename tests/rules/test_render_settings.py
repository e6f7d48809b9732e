"""Outputs + the scene's baseline -> max_depth, spp, band: ranges, monotonicity, extremes."""

import itertools

import numpy as np
import pytest

from magarro.rules.engine import Evaluation
from magarro.rules.expert import TaskSituation
from magarro.rules.render_settings import LATITUDE, Latitude, level_position, task_settings
from magarro.ontology.baseline import Baseline

PAPER = Baseline(max_depth=8, spp=1024)  # the paper's unoptimised settings


def evaluation(rl: float, ls: float, ibs: float) -> Evaluation:
    return Evaluation(rule_set="t", inputs=(), outputs=(("Rl", rl), ("Ls", ls), ("Ibs", ibs)),
                      labels=(), fired=(("R1", 1.0),))


@pytest.fixture(scope="module")
def rule_set(engine):
    return engine.rule_set


def test_label_positions__each_label_alone__maps_to_its_step(rule_set):
    terms = rule_set.variable("Ls").terms
    positions = [level_position(rule_set, "Ls", t.shape.centroid()) for t in terms]
    assert positions == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0])
    assert level_position(rule_set, "Ls", 0.0) == 0.0 and level_position(rule_set, "Ls", 1.0) == 1.0


def test_extremes__vs_everywhere__floors_and_vb_everywhere__baseline(rule_set):
    terms = rule_set.variable("Rl").terms
    low = task_settings(evaluation(*[terms[0].shape.centroid()] * 3), rule_set, PAPER)
    high = task_settings(evaluation(*[terms[-1].shape.centroid()] * 3), rule_set, PAPER)
    assert (low.max_depth, low.spp, low.band_px, low.rr_depth) == (3, 128, 0, 3)
    assert (high.max_depth, high.spp, high.band_px, high.rr_depth) == (8, 1024, 16, 5)


@pytest.mark.parametrize("output", ["Rl", "Ls", "Ibs"])
def test_each_setting__non_decreasing_in_its_output(rule_set, output):
    grid = np.linspace(0.0, 1.0, 401)
    values = []
    for x in grid:
        outputs = {"Rl": 0.5, "Ls": 0.5, "Ibs": 0.5, output: x}
        s = task_settings(evaluation(**{k.lower(): v for k, v in outputs.items()}), rule_set, PAPER)
        values.append({"Rl": s.max_depth, "Ls": s.spp, "Ibs": s.band_px}[output])
    assert all(b >= a for a, b in zip(values, values[1:]))
    assert values[0] < values[-1]


@pytest.mark.parametrize("max_depth, spp", [(1, 1), (1, 7), (2, 1), (3, 16), (8, 1024), (64, 65536)])
def test_tiny_and_huge_baselines__never_below_1_sample_or_depth_1_nor_above_baseline(
        rule_set, max_depth, spp):
    baseline = Baseline(max_depth=max_depth, spp=spp)
    for rl, ls, ibs in itertools.product((0.0, 0.07, 0.5, 1.0), repeat=3):
        s = task_settings(evaluation(rl, ls, ibs), rule_set, baseline)
        assert 1 <= s.max_depth <= max_depth and 1 <= s.spp <= spp
        assert 1 <= s.rr_depth <= s.max_depth and 0 <= s.band_px <= LATITUDE.max_band_px


@pytest.mark.parametrize("field, value", [("max_depth", 0), ("max_depth", -2), ("spp", 0),
                                          ("spp", 2.5), ("rr_depth", 0), ("spp", True)])
def test_baseline__out_of_range__value_error_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        Baseline(**{"max_depth": 8, "spp": 1024, field: value})


@pytest.mark.parametrize("field, value", [("min_depth", 0), ("max_band_px", -1),
                                          ("min_spp_fraction", 0.0), ("min_spp_fraction", 1.5),
                                          ("unbounded_depth_as", 0)])
def test_latitude__out_of_range__value_error_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        Latitude(**{field: value})


def test_unbounded_baseline__top_of_rl_keeps_minus_one__lower_is_finite(rule_set):
    # -1 is read by the rules as they are: the range [3, 16], its top the scene's own -1
    unbounded = Baseline(max_depth=-1, spp=64, rr_depth=5)
    top = task_settings(evaluation(1.0, 1.0, 0.0), rule_set, unbounded)
    low = task_settings(evaluation(0.0, 1.0, 0.0), rule_set, unbounded)
    middle = task_settings(evaluation(0.5, 1.0, 0.0), rule_set, unbounded)
    assert (top.max_depth, top.rr_depth) == (-1, 5)
    assert (low.max_depth, low.rr_depth) == (LATITUDE.min_depth, LATITUDE.min_depth)
    assert LATITUDE.min_depth < middle.max_depth < LATITUDE.unbounded_depth_as


def test_settings__say_which_rules_fired_and_are_frozen(expert):
    glass = TaskSituation(complexity=0.9, neighbour_difference=0.02, size_px=16384,
                          optimisation="VB")
    settings = expert.choose(glass, PAPER)
    assert settings.fired_rules[0] == "R1" and settings.defaulted == () and settings.clipped == ()
    assert (settings.max_depth, settings.spp, settings.band_px) == (3, 128, 0)
    with pytest.raises(AttributeError):
        settings.spp = 4  # type: ignore[misc]


def test_settings__op_vs__the_scenes_own_settings(expert):
    for complexity, size in itertools.product((0.0, 0.5, 1.0), (1, 5000, 1e6)):
        s = expert.choose(TaskSituation(complexity=complexity, neighbour_difference=0.0,
                                        size_px=size, optimisation="VS"), PAPER)
        assert (s.max_depth, s.spp) == (8, 1024)


def test_settings__rule_set_without_render_outputs__value_error():
    from magarro.rules.rule_file import parse_rule_set

    rule_set = parse_rule_set("input X 0 1 : x\n  A 0 0 1 1\noutput Y 0 1 default A : y\n"
                              "  A 0 0 1 1\nrule R: IF X IS A THEN Y IS A\n  because: test\n")
    with pytest.raises(ValueError, match="lacks output"):
        task_settings(evaluation(0.5, 0.5, 0.5), rule_set, PAPER)
