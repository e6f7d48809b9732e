"""rules/roulette: the candidates probed and the choice among them (pure, no Mitsuba)."""

import math

import pytest
from hypothesis import given, strategies as st

from magarro.rules.roulette import (
    MARGIN, NO_ROULETTE_MAX_DEPTH, PROBE_MIN_SAMPLES, RouletteFigures, candidates, choose,
    no_roulette, probe_min_samples, probes_by_samples, worth_probing,
)


def test_a_bounded_small_depth_probes_the_scenes_own_and_no_roulette():
    assert candidates(5, 8) == (5, 9)
    assert no_roulette(8) == 9


def test_an_unbounded_deep_or_unreachable_depth_keeps_the_scenes_own_alone():
    assert candidates(5, -1) == (5,)
    assert candidates(5, NO_ROULETTE_MAX_DEPTH + 1) == (5,)
    assert candidates(9, 8) == (9,)      # roulette never reached: nothing to choose


def test_a_rr_depth_below_one_is_refused():
    with pytest.raises(ValueError, match="rr_depth must be >= 1"):
        candidates(0, 8)


def test_a_clearly_better_candidate_is_chosen():
    figures = [RouletteFigures(rr_depth=5, variance=1.0, cost=1.0),
               RouletteFigures(rr_depth=9, variance=0.83, cost=1.1)]
    choice = choose(figures, own=5)
    assert choice.rr_depth == 9 and choice.ratio == pytest.approx(0.913)
    assert "0.913" in choice.why


def test_a_candidate_within_the_margin_leaves_the_scenes_own():
    figures = [RouletteFigures(rr_depth=5, variance=1.0, cost=1.0),
               RouletteFigures(rr_depth=9, variance=0.9, cost=1.1)]    # 0.99
    choice = choose(figures, own=5)
    assert choice.rr_depth == 5 and choice.ratio == 1.0
    assert "best 0.990" in choice.why


def test_a_dearer_candidate_is_never_chosen():
    figures = [RouletteFigures(rr_depth=5, variance=1.0, cost=1.0),
               RouletteFigures(rr_depth=9, variance=0.93, cost=1.23)]   # cornell: 1.14
    assert choose(figures, own=5).rr_depth == 5


def test_zero_figures_are_never_chosen_and_zero_own_figures_keep_the_scenes_own():
    zero_candidate = [RouletteFigures(rr_depth=5, variance=1.0, cost=1.0),
                      RouletteFigures(rr_depth=9, variance=0.0, cost=1.0)]
    assert choose(zero_candidate, own=5).rr_depth == 5
    zero_own = [RouletteFigures(rr_depth=5, variance=0.0, cost=1.0),
                RouletteFigures(rr_depth=9, variance=0.5, cost=1.0)]
    choice = choose(zero_own, own=5)
    assert choice.rr_depth == 5 and "no variance" in choice.why


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0])
def test_a_figure_not_finite_and_non_negative_is_refused(bad):
    with pytest.raises(ValueError, match="variance must be finite"):
        RouletteFigures(rr_depth=5, variance=bad, cost=1.0)


def test_the_scenes_own_must_be_among_the_candidates():
    with pytest.raises(ValueError, match="not among the candidates"):
        choose([RouletteFigures(rr_depth=9, variance=1.0, cost=1.0)], own=5)


figure = st.floats(min_value=0.0, max_value=1e6, allow_nan=False)


@given(own_v=figure, own_c=figure, other_v=figure, other_c=figure,
       margin=st.floats(min_value=0.0, max_value=0.5))
def test_never_picks_a_candidate_not_better_by_the_margin(own_v, own_c, other_v, other_c,
                                                          margin):
    figures = [RouletteFigures(rr_depth=5, variance=own_v, cost=own_c),
               RouletteFigures(rr_depth=9, variance=other_v, cost=other_c)]
    choice = choose(figures, own=5, margin=margin)
    if choice.rr_depth == 9:
        assert min(own_v, own_c, other_v, other_c) > 0
        assert choice.ratio == pytest.approx((other_v / own_v) * (other_c / own_c))
        assert 0 < choice.ratio < 1 - margin
    else:
        assert choice.ratio == 1.0
    assert MARGIN < 0.5


@pytest.mark.parametrize("budget, waits", [(None, True), (6.0, False), (19.9, False),
                                           (20.0, True), (300.0, True)])
def test_only_a_work_of_twenty_seconds_or_more_or_of_no_budget_asks_for_a_probe(budget, waits):
    assert worth_probing(budget) is waits


def test_a_work_without_a_budget_is_probed_by_its_samples():
    assert probe_min_samples(None) == PROBE_MIN_SAMPLES
    assert probe_min_samples(20.0) == 0           # the budget decided
    assert probes_by_samples(640, 480, 256, PROBE_MIN_SAMPLES)        # 79 M: about 24 s here
    assert not probes_by_samples(160, 120, 64, PROBE_MIN_SAMPLES)     # the demo's size
    assert probes_by_samples(1, 1, 1, 0)


@pytest.mark.parametrize("width, height, spp, bound", [(0, 4, 4, 0), (4, 4, 0, 0), (4, 4, 4, -1)])
def test_probes_by_samples__bad_sizes__value_error(width, height, spp, bound):
    with pytest.raises(ValueError):
        probes_by_samples(width, height, spp, bound)
