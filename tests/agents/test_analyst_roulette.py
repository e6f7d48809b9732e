"""The Analyst's roulette choice (choose-roulette, probe-roulette): a real Analyst agent on a
real scene package; the choice travels in its own answer and in the analysis, and a later
request for the same package and depth reuses it (no probe)."""

from __future__ import annotations

import pytest

from magarro.agents.analyst import roulette_choice
from magarro.agents.scene_package import pack_scene
from magarro.ontology.rendering import (
    ONTOLOGY_NAME as RENDERING, RENDERING as TERMS, AnalyseScene, Analysis, ChooseRoulette,
    Roulette,
)
from magarro.render.scene import load_scene
from magarro.scenes import Baseline
from tests.bad_input.test_analyst_errors import analyst_and_client, blob_server  # noqa: F401

pytestmark = pytest.mark.timeout(120)

# hetero starting roulette at depth 2: no roulette measured 0.90 of its error x cost
EARLY = Baseline(spp=16, max_depth=8, rr_depth=2)


async def test_analyst__choose_roulette__no_roulette_and_the_analysis_reuses_it(
        analyst_and_client, blob_server):  # noqa: F811
    analyst, client = analyst_and_client
    scene = blob_server(pack_scene("hetero", width=128, height=96, baseline=EARLY))
    outcome = await client.request(analyst.address, ChooseRoulette(work_id="w-rr-1", scene=scene),
                                   ontology=RENDERING, timeout=90)
    assert outcome.ok and isinstance(outcome.content, Roulette), outcome
    first = outcome.content
    assert first.rr_depth == 9 and first.own == 2 and first.max_depth == 8
    assert [c.rr_depth for c in first.candidates] == [2, 9] and first.ratio < 0.97
    assert first.seconds > 0
    assert list(analyst.roulettes) == [(scene.sha256, "", 8)]

    outcome = await client.request(analyst.address, AnalyseScene(
        work_id="w-rr-1", scene=scene, tasks=4, probe_roulette=True), ontology=RENDERING,
        timeout=90)
    assert outcome.ok and isinstance(outcome.content, Analysis), outcome
    again = outcome.content.roulette
    assert again.seconds == 0.0      # from the cache: not probed again
    assert again.rr_depth == first.rr_depth and again.candidates == first.candidates

    outcome = await client.request(analyst.address, AnalyseScene(
        work_id="w-rr-2", scene=scene, tasks=4), ontology=RENDERING, timeout=90)
    assert outcome.ok and outcome.content.roulette is None     # not asked: not probed


async def test_analyst__no_probe__no_choice_yet_and_the_analysis_does_not_probe(
        analyst_and_client, blob_server):  # noqa: F811
    # choose-roulette without a probe on a new package: failure at once; the analysis answers
    # without a choice (it never probes: it is on the work's critical path)
    analyst, client = analyst_and_client
    scene = blob_server(pack_scene("hetero", width=128, height=96, baseline=EARLY))
    quick = ChooseRoulette(work_id="w-q-1", scene=scene, probe=False)
    outcome = await client.request(analyst.address, quick, ontology=RENDERING, timeout=30)
    assert not outcome.ok and "no roulette choice" in outcome.reason
    outcome = await client.request(analyst.address, AnalyseScene(
        work_id="w-q-1", scene=scene, tasks=4, probe_roulette=True), ontology=RENDERING,
        timeout=90)
    assert outcome.ok and outcome.content.roulette is None
    assert not analyst.roulettes


async def test_analyst__a_work_of_few_samples__not_probed_a_long_one_probed(
        analyst_and_client, blob_server):  # noqa: F811
    # a work without a time budget waits for a probe only if it renders min-samples pixel
    # samples: 128x96 at 16 spp is 196,608, so a bound above it answers the known choice only
    analyst, client = analyst_and_client
    scene = blob_server(pack_scene("hetero", width=128, height=96, baseline=EARLY))
    short = ChooseRoulette(work_id="w-s-1", scene=scene, min_samples=128 * 96 * 16 + 1)
    outcome = await client.request(analyst.address, short, ontology=RENDERING, timeout=30)
    assert not outcome.ok and "no roulette choice" in outcome.reason
    assert not analyst.roulettes
    long = ChooseRoulette(work_id="w-s-2", scene=scene, spp=64, min_samples=128 * 96 * 16 + 1)
    outcome = await client.request(analyst.address, long, ontology=RENDERING, timeout=90)
    assert outcome.ok and outcome.content.rr_depth == 9, outcome
    outcome = await client.request(analyst.address, short, ontology=RENDERING, timeout=30)
    assert outcome.ok and outcome.content.seconds == 0.0     # the choice made before


def test_roulette_choice__an_unbounded_depth__the_scenes_own_with_nothing_probed():
    scene = load_scene("cornell", width=32, height=32,
                       baseline=Baseline(spp=4, max_depth=-1, rr_depth=5))
    choice = roulette_choice(scene, -1)
    assert (choice.rr_depth, choice.own, choice.candidates) == (5, 5, ())
    assert "no other candidate" in choice.why


def test_roulette_term__round_trip_and_a_choice_outside_the_candidates_refused():
    term = Roulette(rr_depth=9, own=5, max_depth=8, ratio=0.92, why="error x cost 0.920")
    assert TERMS.decode(TERMS.encode(term)) == term
    text = TERMS.encode(term).replace('"rr-depth":9', '"rr-depth":0')
    with pytest.raises(Exception, match="rr-depth"):
        TERMS.decode(text)
    from magarro.ontology.rendering import RouletteCandidate
    with pytest.raises(ValueError, match="not among the candidates"):
        Roulette(rr_depth=7, own=5, max_depth=8, candidates=(
            RouletteCandidate(rr_depth=5, variance=1.0, cost=1.0),
            RouletteCandidate(rr_depth=9, variance=0.8, cost=1.1)))
