"""The engine's safety and speed contract: bad inputs refused, clipping and no-fire reported,
batch path equal to scikit-fuzzy's numbers, stock scikit-fuzzy agreeing with the engine."""

import math

import numpy as np
import pytest

from magarro.rules.engine import FuzzyEngine, InputError
from magarro.rules.rule_file import parse_rule_set

TASK = {"C": 0.9, "Nd": 0.02, "S": 16384.0, "Op": 4.0}


@pytest.mark.parametrize("bad", [math.nan, None, "0.5", True, math.inf, -math.inf, [0.5]])
def test_evaluate__input_not_a_finite_real__input_error_names_it(engine, bad):
    with pytest.raises(InputError, match=r"input C must be"):
        engine.evaluate({**TASK, "C": bad})


def test_evaluate__nan_in_batch__input_error_names_the_row(engine):
    with pytest.raises(InputError, match=r"row 1: input Nd must be finite"):
        engine.evaluate_many([TASK, {**TASK, "Nd": float("nan")}])


@pytest.mark.parametrize("inputs, message", [
    ({"C": 0.5, "Nd": 0.5, "S": 100.0}, r"missing \['Op'\]"),
    ({**TASK, "Colour": 1.0}, r"unknown \['Colour'\]"),
])
def test_evaluate__missing_or_unknown_name__input_error(engine, inputs, message):
    with pytest.raises(InputError, match=message):
        engine.evaluate(inputs)


def test_evaluate__numpy_and_int_inputs__accepted(engine):
    result = engine.evaluate({"C": np.float32(0.9), "Nd": 0, "S": np.int64(16384), "Op": 4})
    assert result.label("Ls") == "VS"


@pytest.mark.parametrize("name, given, used", [("C", 1.7, 1.0), ("C", -0.2, 0.0),
                                               ("S", 0.0, 1.0), ("S", 1e9, 16777216.0),
                                               ("Op", 9.0, 4.0)])
def test_evaluate__value_outside_universe__clipped_and_reported(engine, name, given, used):
    result = engine.evaluate({**TASK, name: given})
    assert [(c.name, c.given, c.used) for c in result.clipped] == [(name, given, used)]
    assert dict(result.inputs)[name] == used
    assert result.outputs == engine.evaluate({**TASK, name: used}).outputs


@pytest.mark.parametrize("name, value", [("C", 0.0), ("C", 1.0), ("Nd", 0.0), ("Nd", 1.0),
                                         ("S", 1.0), ("S", 16777216.0), ("Op", 0.0), ("Op", 4.0)])
def test_evaluate__universe_bounds__not_clipped_and_every_output_fired(engine, name, value):
    result = engine.evaluate({**TASK, name: value})
    assert result.clipped == () and result.defaulted == ()
    assert all(0.0 <= x <= 1.0 for _, x in result.outputs)


SPARSE = """
input X 0 1 : x
  Lo 0 0 0.4 0.6
  Hi 0.4 0.6 1 1
output Y 0 1 default Hi : y
  Lo 0 0 0.4 0.6
  Hi 0.4 0.6 1 1
rule A: IF X IS Lo THEN Y IS Lo
  because: low gives low
rule B: IF X IS Hi THEN Y IS Hi
  because: high gives high
"""


def test_evaluate__firing_below_min_firing__declared_default_used_and_reported():
    # min_firing 0.6: at X = 0.5 both rules fire at 0.5, which counts as nothing firing
    engine = FuzzyEngine(parse_rule_set(SPARSE), min_firing=0.6)
    result = engine.evaluate({"X": 0.5})
    assert result.defaulted == ("Y",) and result.fired == ()
    assert result.output("Y") == engine.rule_set.outputs[0].term("Hi").shape.centroid()
    assert engine.evaluate_many([{"X": 0.5}])[0] == result


def test_evaluate__tiny_firing_degree__default_not_a_collapsed_centroid():
    # Lo ends at 0.6 and Hi starts just below it, rising slowly: near 0.6 both are about 1e-9.
    # scikit-fuzzy's centroid divides by max(area, eps) there; the engine takes the default.
    text = SPARSE.replace("  Lo 0 0 0.4 0.6\n  Hi 0.4 0.6 1 1\noutput",
                          "  Lo 0 0 0.5 0.6\n  Hi 0.599999999 1 1 1\noutput")
    engine = FuzzyEngine(parse_rule_set(text))
    x = 0.5999999995
    assert 0.0 < engine._compiled.firing([[x]]).max() < 1e-6
    result = engine.evaluate({"X": x})
    default = engine.rule_set.outputs[0].term("Hi").shape.centroid()
    assert result.defaulted == ("Y",) and result.output("Y") == default


def test_engine__rule_set_with_unfired_region__refused_at_construction():
    from magarro.rules.rule_file import RuleFileError

    with pytest.raises(RuleFileError, match="output Y is left unfired"):
        FuzzyEngine(parse_rule_set(SPARSE.replace("rule B: IF X IS Hi", "rule B: IF X IS Lo")))


def test_evaluate__skfuzzy_single_and_vectorised_batch__same_numbers(engine):
    rng = np.random.default_rng(7)
    rows = [{"C": float(rng.uniform()), "Nd": float(rng.uniform()),
             "S": float(rng.uniform(1, 70000)), "Op": float(rng.uniform(0, 4))} for _ in range(150)]
    batch = engine.evaluate_many(rows)
    for row, together in zip(rows, batch):
        alone = engine.evaluate(row)
        assert alone.fired_rules == together.fired_rules
        for (name, x), (_, y) in zip(alone.outputs, together.outputs):
            assert abs(x - y) < 1e-9, (row, name)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # skfuzzy 0.5.0 on numpy 2.4
def test_evaluate__same_numbers_as_stock_skfuzzy_simulation(engine):
    # the engine's cached rule order must not change results: compare with a plain simulation
    from skfuzzy import control

    from magarro.rules.engine import _build_simulation

    cached = _build_simulation(engine.rule_set, 101)
    stock = control.ControlSystemSimulation(control.ControlSystem(list(cached.ctrl.rules)))
    for row in [TASK, {"C": 0.3, "Nd": 0.6, "S": 3000.0, "Op": 2.5},
                {"C": 0.55, "Nd": 0.3, "S": 50000.0, "Op": 1.0}]:
        stock.inputs(row)
        stock.compute()
        mine = engine.evaluate(row)
        for name, value in mine.outputs:
            assert value == pytest.approx(stock.output[name], abs=1e-12)


def test_evaluate__rule_order__computed_once_not_per_access(engine):
    system = engine._simulation.ctrl
    assert system.rules is system.rules


def test_evaluate_many__empty__empty_list(engine):
    assert engine.evaluate_many([]) == []


def test_engine__bad_min_firing__value_error(engine):
    with pytest.raises(ValueError, match="min_firing"):
        FuzzyEngine(engine.rule_set, min_firing=0.0)
