"""The Master and the Analyst's roulette choice (rules/roulette): which works render at it.

The agents warm their kernels and render the pilot at the rr_depth of the prepare-scene, sent
before the analysis comes; so a work renders at the choice the Master knew then (an earlier
analysis of the same package and depth) and at most two kernels an agent are built."""

from __future__ import annotations

import pytest

from magarro.ontology.rendering import Roulette, RouletteCandidate, Rules, WorkResult
from magarro.agents.render_summary import roulette_line, summary_text
from tests.master.scripted_agents import Script

BLUE = (0.0, 0.0, 1.0)

pytestmark = pytest.mark.timeout(90)

CHOSEN = Roulette(rr_depth=9, own=5, max_depth=8, ratio=0.92, why="error x cost 0.920",
                  candidates=(RouletteCandidate(rr_depth=5, variance=1.1, cost=3.35),
                              RouletteCandidate(rr_depth=9, variance=0.94, cost=3.64)))


def _seen(agent, work_id: str, what: str) -> set:
    return {rr for kind, work, rr in agent.rr_depths if kind == what and work == work_id}


async def test_master__analyst_chooses_no_roulette__next_work_prepares_and_renders_at_it(farm):
    # work 1 (cold): prepare-scene at the scene's own (None), tasks at rr 5, the analysis says 9;
    # work 2 of the same scene: prepare-scene, announcement and every task at rr 9
    farm.analyst.roulette = CHOSEN
    async with farm.agents(a=Script(colour=BLUE)) as agents:
        cold, warm = farm.work(tag="rr-cold"), farm.work(tag="rr-warm")
        outcomes = [await farm.render(cold), await farm.render(warm)]
    assert all(o.ok and isinstance(o.content, WorkResult) for o in outcomes), outcomes
    agent = agents["a"]
    requests = {r.work_id: r for r in farm.analyst.requests}
    assert requests[cold.work_id].probe_roulette and requests[warm.work_id].probe_roulette

    assert _seen(agent, cold.work_id, "prepare-scene") == {None}
    assert _seen(agent, cold.work_id, "render-task") == {5}
    assert _seen(agent, warm.work_id, "prepare-scene") == {9}
    assert _seen(agent, warm.work_id, "render-task") == {9}
    assert agent.announcements[warm.work_id].baseline.rr_depth == 9

    first, second = [await farm.report(o) for o in outcomes]
    assert first["roulette"]["rr_depth"] == 5 and first["roulette"]["chosen"] == 9
    assert "next work" in first["roulette"]["why"]
    assert second["roulette"]["rr_depth"] == 9 and second["roulette"]["own"] == 5
    assert [c["rr_depth"] for c in second["roulette"]["candidates"]] == [5, 9]


async def test_master__paper_rules__roulette_not_probed_and_the_scenes_own_used(farm):
    farm.analyst.roulette = CHOSEN
    async with farm.agents(b=Script(colour=BLUE)) as agents:
        work = farm.work(tag="rr-paper", rules=Rules.PAPER)
        outcome = await farm.render(work)
    assert outcome.ok, outcome
    assert not next(r for r in farm.analyst.requests if r.work_id == work.work_id).probe_roulette
    assert _seen(agents["b"], work.work_id, "prepare-scene") == {None}
    assert _seen(agents["b"], work.work_id, "render-task") == {5}
    assert "roulette" not in await farm.report(outcome)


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
