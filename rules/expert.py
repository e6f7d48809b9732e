"""A render agent's expert knowledge: its own rule file, evaluated for the tasks it renders.

Each agent may load a different rule file (paper: "each agent may model different expert
knowledge"); `Expert.from_file()` without a path loads the shipped path-tracing set. The task is
described by `TaskSituation`, in the units the render core produces:

- complexity: the task's mean importance, normalised to [0, 1] (input C);
- neighbour_difference: how unlike its neighbours the task is, normalised to [0, 1] (input Nd);
- size_px: width x height in pixels, >= 1 (input S, universe 1 .. 4096 x 4096);
- optimisation: the user's level, one of VS, S, N, B, VB (input Op, 0 .. 4).

A rule set may read only some of these inputs (it must not declare others).
Values outside a universe are clipped by the engine and reported in `TaskSettings.clipped`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from magarro.rules.engine import FuzzyEngine
from magarro.rules.render_settings import TaskSettings, task_settings
from magarro.ontology.baseline import Baseline

PATHTRACING_RULES = Path(__file__).with_name("pathtracing.rules")
OPTIMISATION_LEVELS = ("VS", "S", "N", "B", "VB")
_SITUATION_INPUTS = ("C", "Nd", "S", "Op")


@dataclass(frozen=True, kw_only=True)
class TaskSituation:
    complexity: float
    neighbour_difference: float
    size_px: float
    optimisation: str

    def __post_init__(self):
        if self.optimisation not in OPTIMISATION_LEVELS:
            raise ValueError(f"optimisation must be one of {', '.join(OPTIMISATION_LEVELS)}, "
                             f"got {self.optimisation!r}")

    def inputs(self) -> dict[str, object]:
        """The rule inputs; the engine checks the numbers (NaN, None, strings are refused)."""
        return {"C": self.complexity, "Nd": self.neighbour_difference, "S": self.size_px,
                "Op": float(OPTIMISATION_LEVELS.index(self.optimisation))}


class Expert:
    """One agent's rule set with its engine: task situation + scene baseline -> settings."""

    def __init__(self, engine: FuzzyEngine):
        unknown = set(engine.rule_set.input_names) - set(_SITUATION_INPUTS)
        if unknown:
            raise ValueError(f"rule set {engine.rule_set.name!r} has input(s) "
                             f"{', '.join(sorted(unknown))} that a task situation does not "
                             f"give (it gives {', '.join(_SITUATION_INPUTS)})")
        self.engine = engine

    @classmethod
    def from_file(cls, path: str | Path | None = None, **engine_options) -> Expert:
        return cls(FuzzyEngine.from_file(path or PATHTRACING_RULES, **engine_options))

    @property
    def name(self) -> str:
        return self.engine.rule_set.name

    def choose(self, situation: TaskSituation, baseline: Baseline) -> TaskSettings:
        evaluation = self.engine.evaluate(self._inputs(situation))
        return task_settings(evaluation, self.engine.rule_set, baseline)

    def choose_many(self, situations: Sequence[TaskSituation],
                    baseline: Baseline) -> list[TaskSettings]:
        evaluations = self.engine.evaluate_many([self._inputs(s) for s in situations])
        return [task_settings(e, self.engine.rule_set, baseline) for e in evaluations]

    def _inputs(self, situation: TaskSituation) -> dict[str, object]:
        """The inputs this rule set reads (a rule set may ignore some, e.g. size)."""
        wanted = self.engine.rule_set.input_names
        return {k: v for k, v in situation.inputs().items() if k in wanted}
