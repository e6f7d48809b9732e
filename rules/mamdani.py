"""Vectorised Mamdani inference, numerically the same as scikit-fuzzy 0.5.0's control system.

scikit-fuzzy evaluates one input at a time in Python (about 2 ms per evaluation of the 28-rule
set even with its rule order cached); this module evaluates N tasks at once with numpy, for the
batch path and for the firing degrees that the engine reports. It follows scikit-fuzzy's steps
exactly, so that both paths give the same numbers (the tests hold them within 1e-9):

- fuzzification: the trapezoids, evaluated exactly (scikit-fuzzy interpolates them on a universe
  that holds every breakpoint, which is the same);
- a clause is the max over its labels (OR), a rule the min over its clauses (AND);
- a term's activation is the max over the rules that conclude it (terms no rule concludes take
  no part);
- the output membership is max over terms of min(activation, trapezoid), sampled on the output
  universe plus, for each term, the points where its trapezoid crosses its activation (the points
  scikit-fuzzy adds), and defuzzified by the centroid of that piecewise-linear function.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magarro.rules.rule_file import RuleSet, Variable

_EPS = np.finfo(float).eps


def input_universe(variable: Variable) -> np.ndarray:
    """The breakpoints and ends: interpolating between them is exact for trapezoids."""
    points = {variable.low, variable.high}
    for term in variable.terms:
        points.update(term.shape.points)
    return np.array(sorted(points), dtype=float)


def output_universe(variable: Variable, resolution: int) -> np.ndarray:
    """`resolution` evenly spaced points plus every breakpoint of the output's terms."""
    grid = set(np.linspace(variable.low, variable.high, resolution).tolist())
    return np.array(sorted(grid | set(input_universe(variable).tolist())), dtype=float)


def trapezoids(x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Degrees of x (any shape) in each trapezoid of points (T, 4): shape x.shape + (T,).

    Precondition (checked by validation): a vertical edge (a == b or c == d) lies only at an end
    of the universe, and x lies inside it, so such an edge's side is simply 1.
    """
    x = np.asarray(x, dtype=float)[..., None]
    a, b, c, d = (points[:, k] for k in range(4))
    rise_k = np.divide(1.0, b - a, out=np.zeros_like(a), where=b > a)
    fall_k = np.divide(1.0, d - c, out=np.zeros_like(d), where=d > c)
    rising = (x - a) * rise_k + (b <= a)
    falling = (d - x) * fall_k + (d <= c)
    return np.clip(np.minimum(rising, falling), 0.0, 1.0)


def best_labels(x: np.ndarray, points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the term with the highest degree at each x (N,); ties go to the nearer centre."""
    degrees = np.round(trapezoids(x, points), 12)
    tie_break = -np.abs(centres[None, :] - np.asarray(x, dtype=float)[:, None]) * 1e-6
    return np.argmax(degrees + np.where(degrees == degrees.max(axis=1, keepdims=True),
                                        tie_break, -1.0), axis=1)


@dataclass(frozen=True)
class _Output:
    name: str
    universe: np.ndarray  # (U,)
    points: np.ndarray  # (T, 4)
    concludes: np.ndarray  # (R, T) bool: rule r concludes term t
    used: np.ndarray  # (T,) bool: some rule concludes term t


class CompiledRules:
    """A validated rule set turned into arrays, for evaluation of many inputs at once."""

    def __init__(self, rule_set: RuleSet, *, output_resolution: int = 101):
        self.rule_set = rule_set
        self._input_points = [_points(v) for v in rule_set.inputs]
        rules = rule_set.rules
        # masks[i]: (R, T_i) labels of input i that each rule's clause accepts; has[i]: (R,)
        self._masks, self._has = [], []
        for variable in rule_set.inputs:
            mask = np.zeros((len(rules), len(variable.terms)), dtype=bool)
            has = np.zeros(len(rules), dtype=bool)
            for r, rule in enumerate(rules):
                for clause in rule.when:
                    if clause.variable == variable.name:
                        has[r] = True
                        for label in clause.labels:
                            mask[r, variable.labels.index(label)] = True
            self._masks.append(mask)
            self._has.append(has)
        # the same, as plain lists for one task at a time
        self._scalar_terms = []
        for points in self._input_points:
            terms = []
            for a, b, c, d in points.tolist():
                terms.append((a, d, 1.0 / (b - a) if b > a else 0.0,
                              1.0 / (d - c) if d > c else 0.0, float(b <= a), float(d <= c)))
            self._scalar_terms.append(terms)
        self._clauses = [[(i, np.flatnonzero(self._masks[i][r]).tolist())
                          for i in range(len(rule_set.inputs)) if self._has[i][r]]
                         for r in range(len(rules))]
        self._concluding = [[r for r, rule in enumerate(rules)
                             if any(c.variable == v.name for c in rule.then)]
                            for v in rule_set.outputs]
        self._outputs = []
        for variable in rule_set.outputs:
            concludes = np.zeros((len(rules), len(variable.terms)), dtype=bool)
            for r, rule in enumerate(rules):
                for conclusion in rule.then:
                    if conclusion.variable == variable.name:
                        concludes[r, variable.labels.index(conclusion.label)] = True
            self._outputs.append(_Output(
                name=variable.name, universe=output_universe(variable, output_resolution),
                points=_points(variable), concludes=concludes, used=concludes.any(axis=0)))

    def firing(self, values: np.ndarray) -> np.ndarray:
        """Firing degree of every rule: values (N, inputs) -> (N, R)."""
        values = np.atleast_2d(np.asarray(values, dtype=float))
        firing = np.ones((values.shape[0], len(self.rule_set.rules)))
        for i, points in enumerate(self._input_points):
            degrees = trapezoids(values[:, i], points)  # (N, T_i)
            accepted = np.where(self._masks[i][None, :, :], degrees[:, None, :], 0.0)
            clause = np.where(self._has[i][None, :], accepted.max(axis=2), 1.0)
            np.minimum(firing, clause, out=firing)
        return firing

    def firing_one(self, values) -> list[float]:
        """`firing` for one task in plain Python (numpy's per-call cost would dominate), with
        the same floating-point operations, so both give identical degrees."""
        degrees = []
        for x, terms in zip(values, self._scalar_terms):
            row = []
            for a, d, rise_k, fall_k, rise_1, fall_1 in terms:
                rising = (x - a) * rise_k + rise_1
                falling = (d - x) * fall_k + fall_1
                row.append(min(max(min(rising, falling), 0.0), 1.0))
            degrees.append(row)
        return [min([max([degrees[i][t] for t in labels]) for i, labels in clauses], default=1.0)
                for clauses in self._clauses]

    def strongest_one(self, firing: list[float]) -> list[float]:
        """Per output, the strongest activation of any of its terms, for one task."""
        return [max((firing[r] for r in rules), default=0.0) for rules in self._concluding]

    def activations(self, firing: np.ndarray) -> list[np.ndarray]:
        """Per output, the activation of each term (N, T); -1 marks terms no rule concludes."""
        result = []
        for output in self._outputs:
            act = np.where(output.concludes[None, :, :], firing[:, :, None], 0.0).max(axis=1)
            result.append(np.where(output.used[None, :], act, -1.0))
        return result

    def centroids(self, activations: list[np.ndarray]) -> list[np.ndarray]:
        """Per output, the centroid of the clipped and aggregated terms (N,); NaN if area 0."""
        return [_centroid(output, act) for output, act in zip(self._outputs, activations)]


def _points(variable: Variable) -> np.ndarray:
    return np.array([term.shape.points for term in variable.terms], dtype=float)


def _centroid(output: _Output, act: np.ndarray) -> np.ndarray:
    n = act.shape[0]
    a, b, c, d = (output.points[None, :, k] for k in range(4))
    inside = (act > 0.0) & (act < 1.0)  # crossing points exist only strictly inside (0, 1)
    rise = np.where(inside & (b > a), a + act * (b - a), np.nan)
    fall = np.where(inside & (d > c), d - act * (d - c), np.nan)
    extra = np.concatenate([rise, fall], axis=1)
    extra = np.where(np.isnan(extra), output.universe[0], extra)  # duplicates add no area
    x = np.sort(np.concatenate([np.broadcast_to(output.universe, (n, output.universe.size)),
                                extra], axis=1), axis=1)  # (N, P)
    clipped = np.minimum(trapezoids(x, output.points), act[:, None, :])  # (N, P, T)
    y = np.maximum(clipped.max(axis=2), 0.0)  # unused terms (act -1) drop out here
    x1, x2, y1, y2 = x[:, :-1], x[:, 1:], y[:, :-1], y[:, 1:]
    width = x2 - x1
    area = 0.5 * width * (y1 + y2)
    with np.errstate(divide="ignore", invalid="ignore"):
        moment = x1 + width * (y1 + 2.0 * y2) / (3.0 * (y1 + y2))
    moment = np.where(area > 0.0, moment, 0.0)
    total = area.sum(axis=1)
    centre = (moment * area).sum(axis=1) / np.fmax(total, _EPS)
    return np.where(y.sum(axis=1) > 0.0, centre, np.nan)
