"""render/roulette: the Analyst's probe of where Russian roulette starts, on real Mitsuba scenes."""

import pytest

from magarro.ontology.rectangle import Rectangle
from magarro.render.roulette import probe, probe_rects
from magarro.render.scene import load_scene
from magarro.rules.roulette import RouletteFigures, candidates, choose
from magarro.scenes import Baseline


def test_the_probe_stripes_are_an_eighth_of_the_rows_spread_over_the_image():
    rects = probe_rects(640, 480)
    assert rects[0] == Rectangle(0, 14, 640, 4)
    assert len(rects) == 15 and sum(r.size for r in rects) == 640 * 480 // 8
    assert all(r.fits(640, 480) for r in rects)


def test_an_image_lower_than_a_stripe_period_still_gets_one_stripe():
    assert probe_rects(10, 3) == [Rectangle(0, 0, 10, 3)]
    with pytest.raises(ValueError, match="no pixel"):
        probe_rects(0, 5)


def test_roulette_from_the_second_vertex_loses_to_no_roulette_in_hetero():
    # hetero's glass and mirror keep paths alive whose throughput roulette cuts hard from
    # depth 2: no roulette's variance 0.68 of it for 1.32x the ray queries (128x96: 0.90)
    scene = load_scene("hetero", width=128, height=96,
                       baseline=Baseline(spp=16, max_depth=8, rr_depth=2))
    figures = probe(scene, candidates(2, 8), max_depth=8, spp=16)
    assert [f.rr_depth for f in figures] == [2, 9]
    early, none = figures
    assert none.variance < 0.8 * early.variance
    assert none.cost > 1.2 * early.cost        # deterministic: ray queries, not seconds
    choice = choose(_rules(figures), own=2)
    assert choice.rr_depth == 9 and choice.ratio < 0.95


def test_the_cornell_box_keeps_roulette_from_the_first_bounce():
    # a closed box of diffuse walls: without roulette every path runs to max_depth (1.63x
    # the ray queries) for a variance only 0.69 of roulette's from depth 1
    scene = load_scene("cornell", width=64, height=64,
                       baseline=Baseline(spp=16, max_depth=6, rr_depth=1))
    figures = probe(scene, candidates(1, 6), max_depth=6, spp=16)
    assert figures[1].cost > 1.5 * figures[0].cost
    assert choose(_rules(figures), own=1).rr_depth == 1


def test_a_scene_with_nothing_to_choose_is_not_probed():
    scene = load_scene("cornell", width=32, height=32,
                       baseline=Baseline(spp=4, max_depth=-1, rr_depth=5))
    assert probe(scene, candidates(5, -1), max_depth=-1) == ()


def test_the_probe_needs_two_halves_two_rounds_and_distinct_candidates(cornell32):
    with pytest.raises(ValueError, match="at least 2 samples"):
        probe(cornell32, (5, 7), max_depth=6, spp=1)
    with pytest.raises(ValueError, match="at least two rounds"):
        probe(cornell32, (5, 7), max_depth=6, rounds=1)
    with pytest.raises(ValueError, match="distinct"):
        probe(cornell32, (5, 5), max_depth=6)


def _rules(figures):
    return [RouletteFigures(rr_depth=f.rr_depth, variance=f.variance, cost=f.cost)
            for f in figures]
