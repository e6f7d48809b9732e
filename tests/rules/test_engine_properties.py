"""Properties over any finite inputs: outputs finite and inside [0, 1], single == batch,
settings inside their ranges; and evaluation from several threads at once."""

import threading

from hypothesis import given, settings, strategies as st

from magarro.rules.render_settings import task_settings
from magarro.ontology.baseline import Baseline

anything = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)
inside = {"C": st.floats(0, 1), "Nd": st.floats(0, 1), "S": st.floats(1, 16777216),
          "Op": st.floats(0, 4)}


@settings(max_examples=60, deadline=None)
@given(c=anything, nd=anything, s=anything, op=anything)
def test_any_finite_inputs__outputs_in_unit_interval_and_single_equals_batch(engine, c, nd, s, op):
    row = {"C": c, "Nd": nd, "S": s, "Op": op}
    alone = engine.evaluate(row)
    (together,) = engine.evaluate_many([row])
    assert alone.defaulted == () == together.defaulted
    assert alone.fired_rules == together.fired_rules and alone.labels == together.labels
    for (name, x), (_, y) in zip(alone.outputs, together.outputs):
        assert 0.0 <= x <= 1.0 and abs(x - y) < 1e-9, name
    clipped = {k.name for k in alone.clipped}
    assert clipped == {name for name, v in row.items()
                       if not engine.rule_set.variable(name).low <= v
                       <= engine.rule_set.variable(name).high}


@settings(max_examples=40, deadline=None)
@given(row=st.fixed_dictionaries(inside), depth=st.integers(1, 64), spp=st.integers(1, 1 << 16))
def test_inside_universe__settings_within_documented_ranges(engine, row, depth, spp):
    baseline = Baseline(max_depth=depth, spp=spp)
    s = task_settings(engine.evaluate(row), engine.rule_set, baseline)
    assert min(3, depth) <= s.max_depth <= depth and 1 <= s.spp <= spp
    assert s.spp >= max(1, int(spp / 8)) and 0 <= s.band_px <= 16


def test_evaluate__four_threads_at_once__same_results_as_one_by_one(engine):
    rows = [{"C": i / 40, "Nd": (i * 7 % 40) / 40, "S": 100.0 * (i + 1), "Op": i % 5}
            for i in range(40)]
    expected = [engine.evaluate(r).outputs for r in rows]
    results: dict[int, list] = {}

    def work(k):
        results[k] = [engine.evaluate(r).outputs for r in rows]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert all(results[k] == expected for k in range(4))


def test_evaluate__output_on_a_crossing_of_two_labels__single_and_batch_name_the_same_label(engine):
    # Nd = 0.3 puts Ibs at 0.375, where S and N hold it to the same degree: both paths once broke
    # that tie differently (single N, batch S); now both use one tie rule.
    row = {"C": 0.0, "Nd": 0.3, "S": 100.0, "Op": 2.0}
    alone = engine.evaluate(row)
    (together,) = engine.evaluate_many([row])
    assert abs(alone.output("Ibs") - 0.375) < 1e-9
    assert alone.labels == together.labels
