"""The Master and the Analyst's roulette choice (rules/roulette): asked before the prepare-scene,
since the agents warm their kernels and render the pilot at its rr_depth (at most two kernels
an agent), then carried by the announcement and every render-task."""

from __future__ import annotations

import pytest

from magarro.agents.render_summary import roulette_line, summary_text
from magarro.rules.roulette import PROBE_MIN_SAMPLES
from magarro.ontology.rendering import (
    AnalyseScene, ChooseRoulette, Roulette, RouletteCandidate, Rules, WorkResult,
)
from tests.master.scripted_agents import Script

BLUE = (0.0, 0.0, 1.0)

pytestmark = pytest.mark.timeout(90)

CHOSEN = Roulette(rr_depth=9, own=5, max_depth=8, ratio=0.92, why="error x cost 0.920",
                  candidates=(RouletteCandidate(rr_depth=5, variance=1.1, cost=3.35),
                              RouletteCandidate(rr_depth=9, variance=0.94, cost=3.64)))


def _seen(agent, work_id: str, what: str) -> set:
    return {rr for kind, work, rr in agent.rr_depths if kind == what and work == work_id}


def _asked(farm, work_id: str, kind) -> list:
    return [r for r in farm.analyst.requests if r.work_id == work_id and isinstance(r, kind)]


async def test_master__no_choice_yet__the_first_work_at_the_scenes_own_the_next_at_the_probes(farm):
    # choose-roulette without a probe first: no choice yet, so the first work renders at the
    # scene's own (5) and the Analyst probes after its analysis, beside it (never stalling it);
    # the second work's prepare-scene, announcement and every task carry the probe's 9, and
    # the third does not ask again (the Master keeps the answer)
    farm.analyst.roulette = CHOSEN
    async with farm.agents(a=Script(colour=BLUE)) as agents:
        works = farm.work(tag="rr-1"), farm.work(tag="rr-2"), farm.work(tag="rr-3")
        outcomes = [await farm.render(work) for work in works]
    assert all(o.ok and isinstance(o.content, WorkResult) for o in outcomes), outcomes
    agent = agents["a"]
    assert _seen(agent, works[0].work_id, "prepare-scene") == {None}
    assert _seen(agent, works[0].work_id, "render-task") == {5}
    asked = _asked(farm, works[0].work_id, ChooseRoulette)
    assert [a.probe for a in asked] == [False, True]
    # no time budget: a probe if the scene renders PROBE_MIN_SAMPLES (the Analyst tells)
    assert asked[1].min_samples == PROBE_MIN_SAMPLES
    for work in works[1:]:
        assert _seen(agent, work.work_id, "prepare-scene") == {9}
        assert _seen(agent, work.work_id, "render-task") == {9}
        assert agent.announcements[work.work_id].baseline.rr_depth == 9
    for work in works:
        assert _asked(farm, work.work_id, AnalyseScene)[0].probe_roulette
    assert not _asked(farm, works[2].work_id, ChooseRoulette)

    first = (await farm.report(outcomes[0]))["roulette"]
    assert (first["rr_depth"], first["chosen"]) == (5, None)
    assert "probe beside it" in first["why"]
    report = await farm.report(outcomes[1])
    assert report["roulette"]["rr_depth"] == 9 and report["roulette"]["own"] == 5
    assert [c["rr_depth"] for c in report["roulette"]["candidates"]] == [5, 9]
    assert "roulette" in report["phases_seconds"]


async def test_master__paper_rules__roulette_not_asked_and_the_scenes_own_used(farm):
    farm.analyst.roulette = CHOSEN
    async with farm.agents(b=Script(colour=BLUE)) as agents:
        work = farm.work(tag="rr-paper", rules=Rules.PAPER)
        outcome = await farm.render(work)
    assert outcome.ok, outcome
    assert not _asked(farm, work.work_id, ChooseRoulette)
    assert not _asked(farm, work.work_id, AnalyseScene)[0].probe_roulette
    assert _seen(agents["b"], work.work_id, "prepare-scene") == {None}
    assert _seen(agents["b"], work.work_id, "render-task") == {5}
    assert "roulette" not in await farm.report(outcome)


async def test_master__no_roulette_answer__the_scenes_own_and_the_work_goes_on(farm):
    # the Analyst refuses choose-roulette (an older Analyst): the work renders at rr 5
    farm.analyst.roulette = None
    async with farm.agents(c=Script(colour=BLUE)) as agents:
        work = farm.work(tag="rr-none", scene=await farm.blobs.upload(
            farm.repository_url, b"another scene the scripted agents never open"))
        outcome = await farm.render(work)
    assert outcome.ok, outcome
    assert _seen(agents["c"], work.work_id, "prepare-scene") == {None}
    assert _seen(agents["c"], work.work_id, "render-task") == {5}
    roulette = (await farm.report(outcome))["roulette"]
    assert (roulette["rr_depth"], roulette["own"], roulette["chosen"]) == (5, 5, None)
    assert roulette_line(roulette).startswith(
        "Russian roulette from depth 5 (the scene's: 5): not probed")


def test_summary__roulette__the_choice_the_scenes_own_and_the_probes_figures():
    roulette = {"rr_depth": 9, "own": 5, "chosen": 9, "max_depth": 8, "ratio": 0.92,
                "probe_seconds": 0.81, "why": "error x cost 0.920 of the scene's own",
                "candidates": [{"rr_depth": 5, "variance": 1.1, "cost": 3.35},
                               {"rr_depth": 9, "variance": 0.94, "cost": 3.64}]}
    line = roulette_line(roulette)
    assert line == ("no Russian roulette (the scene's: 5): error x cost 0.920 of the scene's "
                    "own; measured rr 5: variance 1.1, cost 3.35, rr none: variance 0.94, "
                    "cost 3.64 (probe 0.81s)")
    kept = roulette_line({**roulette, "rr_depth": 5, "probe_seconds": 0.0, "candidates": []})
    assert kept.startswith("Russian roulette from depth 5 (the scene's: 5)")
    text = summary_text({"work_id": "w", "scene": "s", "image": [4, 4], "level": 3,
                         "optimisation": "VS", "tasks": 0, "agents": [], "auction_rounds": 0,
                         "phases_seconds": {}, "total_seconds": 1.0, "per_task": [],
                         "roulette": roulette})
    assert line in text
