"""Per-agent expert knowledge: two agents with different rule files choose differently."""

import pytest

from magarro.rules.expert import Expert, TaskSituation
from magarro.ontology.baseline import Baseline

PAPER = Baseline(max_depth=8, spp=1024)
GLASS_AT_VB = TaskSituation(complexity=0.9, neighbour_difference=0.02, size_px=16384,
                            optimisation="VB")


def test_two_agents__same_task__different_settings(expert, cautious_expert):
    # same glass task at Op=VB: the path-tracing expert cuts hard, the cautious one keeps depth
    aggressive = expert.choose(GLASS_AT_VB, PAPER)
    cautious = cautious_expert.choose(GLASS_AT_VB, PAPER)
    assert (aggressive.max_depth, aggressive.spp) == (3, 128)
    assert cautious.max_depth == 8 and 128 < cautious.spp < 1024
    assert cautious.fired_rules == ("K2", "K3") and aggressive.fired_rules[0] == "R1"
    assert cautious.evaluation.rule_set == "cautious"


def test_cautious_agent__reads_only_its_inputs__others_of_the_situation_ignored(cautious_expert):
    a = cautious_expert.choose(GLASS_AT_VB, PAPER)
    b = cautious_expert.choose(TaskSituation(complexity=0.0, neighbour_difference=0.02,
                                             size_px=1, optimisation="VB"), PAPER)
    assert (a.max_depth, a.spp, a.band_px) == (b.max_depth, b.spp, b.band_px)


def test_choose_many__same_as_one_by_one(expert, cautious_expert):
    situations = [TaskSituation(complexity=c, neighbour_difference=d, size_px=s, optimisation=o)
                  for c, d, s, o in [(0.9, 0.02, 16384, "VB"), (0.05, 0.5, 100, "N"),
                                     (0.6, 0.9, 1e6, "B")]]
    for agent in (expert, cautious_expert):
        together = agent.choose_many(situations, PAPER)
        alone = [agent.choose(s, PAPER) for s in situations]
        assert [(s.max_depth, s.spp, s.band_px) for s in together] == \
               [(s.max_depth, s.spp, s.band_px) for s in alone]


def test_situation__unknown_optimisation_level__value_error():
    with pytest.raises(ValueError, match="optimisation must be one of"):
        TaskSituation(complexity=0.5, neighbour_difference=0.5, size_px=100, optimisation="MAX")


def test_expert__rule_set_with_input_a_situation_lacks__value_error(tmp_path):
    path = tmp_path / "odd.rules"
    path.write_text("input Gloss 0 1 : g\n  A 0 0 1 1\n"
                    "output Rl 0 1 default A : r\n  A 0 0 1 1\n"
                    "output Ls 0 1 default A : l\n  A 0 0 1 1\n"
                    "output Ibs 0 1 default A : i\n  A 0 0 1 1\n"
                    "rule G: IF Gloss IS A THEN Rl IS A AND Ls IS A AND Ibs IS A\n  because: t\n")
    with pytest.raises(ValueError, match="Gloss"):
        Expert.from_file(path)
