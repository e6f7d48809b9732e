"""The fuzzy engine: a validated rule set evaluated on scikit-fuzzy 0.5.0, fast and safe.

Measured on scikit-fuzzy 0.5.0 (docs/measured-facts.md#scikit-fuzzy-050) and handled here:

- `ControlSystem.rules` re-derives the rule order on every access (17-26 ms per evaluation of 28
  rules): `_OrderedControlSystem` derives it once per graph and keeps it; one simulation is built
  per engine and reused (a new one per evaluation leaks about 9 KB);
- NaN input is evaluated silently wrong: inputs that are not finite real numbers (NaN, inf,
  None, strings, bools) raise `InputError`; finite values outside a universe are clipped to it
  and the clipping is reported in the result;
- when no rule fires, scikit-fuzzy leaves the output key out; for firing degrees near zero its
  centroid collapses (it divides by max(area, machine epsilon)). Here an output whose strongest
  term activation is below `min_firing` takes its declared default label's centroid, and the
  result names it in `defaulted`;
- `&` binds tighter than `|` in rule expressions: rules are built as trees from the parsed file
  (AND of clauses, each an OR over labels), never from operator-precedence text.

`evaluate` runs one task through scikit-fuzzy; `evaluate_many` runs many through the vectorised
`CompiledRules`, which reproduces scikit-fuzzy's arithmetic (tests hold both within 1e-9).
"""

from __future__ import annotations

import functools
import math
import numbers
import operator
import threading
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magarro.rules.mamdani import CompiledRules, best_labels, input_universe, output_universe
from magarro.rules.rule_file import RuleSet, load_rule_set
from magarro.rules.validation import validate

DEFAULT_MIN_FIRING = 1e-6  # below this an output counts as not fired (skfuzzy's centroid collapses)
DEFAULT_OUTPUT_RESOLUTION = 101  # evenly spaced points of each output universe, plus breakpoints
_BATCH_CHUNK = 256  # rows per vectorised step: temporaries stay around 1 MB


class InputError(ValueError):
    """An input that cannot be evaluated: missing, unknown, or not a finite real number."""


@dataclass(frozen=True, kw_only=True)
class Clipped:
    name: str
    given: float
    used: float


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    """One evaluation of a rule set: crisp outputs and how they came about."""

    rule_set: str
    inputs: tuple[tuple[str, float], ...]  # the values used, after clipping
    outputs: tuple[tuple[str, float], ...]  # crisp (defuzzified) outputs
    labels: tuple[tuple[str, str], ...]  # per output, its best-matching label
    fired: tuple[tuple[str, float], ...]  # (rule id, firing degree), strongest first
    clipped: tuple[Clipped, ...] = ()  # inputs that were outside their universe
    defaulted: tuple[str, ...] = ()  # outputs no rule fired, set to their default

    def output(self, name: str) -> float:
        return dict(self.outputs)[name]

    def label(self, name: str) -> str:
        return dict(self.labels)[name]

    @property
    def fired_rules(self) -> tuple[str, ...]:
        return tuple(rule_id for rule_id, _ in self.fired)


class FuzzyEngine:
    """Evaluates one validated rule set. One engine per agent; evaluation is thread-safe."""

    def __init__(self, rule_set: RuleSet, *, min_firing: float = DEFAULT_MIN_FIRING,
                 output_resolution: int = DEFAULT_OUTPUT_RESOLUTION):
        if not 0.0 < min_firing < 1.0:
            raise ValueError(f"min_firing must be in (0, 1), got {min_firing!r}")
        if isinstance(output_resolution, bool) or not isinstance(output_resolution, int) \
                or output_resolution < 2:
            raise ValueError(f"output_resolution must be an integer >= 2, "
                             f"got {output_resolution!r}")
        validate(rule_set)  # cheap (milliseconds), and a RuleSet may come from parse_rule_set
        self.rule_set = rule_set
        self.min_firing = min_firing
        self._compiled = CompiledRules(rule_set, output_resolution=output_resolution)
        self._defaults = {v.name: v.term(v.default).shape.centroid() for v in rule_set.outputs}
        self._default_values = np.array([self._defaults[v.name] for v in rule_set.outputs])
        self._labels = [np.array(v.labels, dtype=object) for v in rule_set.outputs]
        self._label_shapes = [(np.array([t.shape.points for t in v.terms], dtype=float),
                               np.array([t.shape.centroid() for t in v.terms]))
                              for v in rule_set.outputs]
        self._rule_ids = [rule.id for rule in rule_set.rules]
        self._simulation = _build_simulation(rule_set, output_resolution)
        self._lock = threading.Lock()

    @classmethod
    def from_file(cls, path: str | Path, **options) -> FuzzyEngine:
        return cls(load_rule_set(path), **options)

    def evaluate(self, inputs: Mapping[str, object]) -> Evaluation:
        """Evaluate one task through scikit-fuzzy (cached rule order, reused simulation)."""
        values, clipped = self._checked(inputs, where="")
        firing = self._compiled.firing_one(values.tolist())
        strongest = self._compiled.strongest_one(firing)
        with self._lock:
            simulation = self._simulation
            for name, value in zip(self.rule_set.input_names, values.tolist()):
                simulation.input[name] = value
            with warnings.catch_warnings():
                # skfuzzy 0.5.0 calls np.maximum(a, b, out) positionally: deprecated in numpy 2.4
                warnings.simplefilter("ignore", DeprecationWarning)
                simulation.compute()
            computed = dict(simulation.output)
        outputs, defaulted = [], []
        for output, best in zip(self.rule_set.output_names, strongest):
            if best >= self.min_firing:
                if output not in computed:  # cannot happen for a validated set: say so loudly
                    raise RuntimeError(f"scikit-fuzzy gave no {output} although rules fired")
                outputs.append((output, float(computed[output])))
            else:
                outputs.append((output, self._defaults[output]))
                defaulted.append(output)
        order = sorted((i for i, f in enumerate(firing) if f >= self.min_firing),
                       key=lambda i: (-firing[i], i))
        return Evaluation(
            rule_set=self.rule_set.name,
            inputs=tuple(zip(self.rule_set.input_names, values.tolist())),
            outputs=tuple(outputs),
            labels=tuple((n, self._label_of(j, x)) for j, (n, x) in enumerate(outputs)),
            fired=tuple((self._rule_ids[i], firing[i]) for i in order),
            clipped=clipped, defaulted=tuple(defaulted))

    def evaluate_many(self, rows: Sequence[Mapping[str, object]]) -> list[Evaluation]:
        """Evaluate many tasks at once (vectorised; same numbers as `evaluate`)."""
        checked = [self._checked(row, where=f"row {k}: ") for k, row in enumerate(rows)]
        results = []
        for start in range(0, len(checked), _BATCH_CHUNK):  # bounded temporaries
            chunk = checked[start:start + _BATCH_CHUNK]
            firing = self._compiled.firing(np.array([v for v, _ in chunk]))
            activations = self._compiled.activations(firing)
            centroids = self._compiled.centroids(activations)
            crisp = np.stack([np.where(act.max(axis=1) >= self.min_firing, centroid, np.nan)
                              for act, centroid in zip(activations, centroids)], axis=1)
            results += self._assemble(chunk, firing, crisp)
        return results

    def _checked(self, inputs: Mapping[str, object], *, where: str):
        if not isinstance(inputs, Mapping):
            raise InputError(f"{where}inputs must be a mapping of input name to number, "
                             f"got {type(inputs).__name__}")
        names = self.rule_set.input_names
        unknown = sorted(set(inputs) - set(names), key=str)
        missing = [n for n in names if n not in inputs]
        if unknown or missing:
            raise InputError(f"{where}rule set {self.rule_set.name!r} takes inputs "
                             f"{', '.join(names)}; missing {missing or 'none'}, "
                             f"unknown {unknown or 'none'}")
        values, clipped = [], []
        for variable in self.rule_set.inputs:
            given = inputs[variable.name]
            if isinstance(given, bool) or not isinstance(given, numbers.Real):
                raise InputError(f"{where}input {variable.name} must be a real number, got "
                                 f"{type(given).__name__} {given!r}")
            value = float(given)
            if not math.isfinite(value):
                raise InputError(f"{where}input {variable.name} must be finite, got {value!r}")
            used = min(max(value, variable.low), variable.high)
            if used != value:
                clipped.append(Clipped(name=variable.name, given=value, used=used))
            values.append(used)
        return np.array(values), tuple(clipped)

    def _label_of(self, j: int, x: float) -> str:
        """Output j's best label at x: the batch path's choice (one tie rule for both paths)."""
        return str(self._labels[j][best_labels(np.array([x]), *self._label_shapes[j])[0]])

    def _assemble(self, checked, firing: np.ndarray, crisp: np.ndarray) -> list[Evaluation]:
        """Evaluations from firing degrees (N, R) and crisp outputs (N, O; NaN: none fired)."""
        names = self.rule_set.output_names
        defaulted = np.isnan(crisp)
        crisp = np.where(defaulted, self._default_values[None, :], crisp)
        labels = [self._labels[j][best_labels(crisp[:, j], *self._label_shapes[j])]
                  for j in range(len(names))]
        strong = firing >= self.min_firing
        ids = self._rule_ids
        results = []
        for k, (values, clipped) in enumerate(checked):
            order = sorted(np.flatnonzero(strong[k]).tolist(), key=lambda i: (-firing[k, i], i))
            results.append(Evaluation(
                rule_set=self.rule_set.name,
                inputs=tuple(zip(self.rule_set.input_names, values.tolist())),
                outputs=tuple(zip(names, crisp[k].tolist())),
                labels=tuple((n, labels[j][k]) for j, n in enumerate(names)),
                fired=tuple((ids[i], float(firing[k, i])) for i in order),
                clipped=clipped,
                defaulted=tuple(n for j, n in enumerate(names) if defaulted[k, j])))
        return results


def _build_simulation(rule_set: RuleSet, output_resolution: int):
    """A scikit-fuzzy simulation of the rule set, with the rule order computed once."""
    import skfuzzy
    from skfuzzy import control

    class _OrderedControlSystem(control.ControlSystem):
        """ControlSystem whose rule order and variable lists are derived once per graph."""

        @property
        def rules(self):
            graph = self.__dict__.get("graph")
            if self.__dict__.get("_ordered_for") is not graph:
                self._ordered = tuple(control.ControlSystem.rules.fget(self))
                self._ordered_for = graph
            return self._ordered

    variables = {}
    for variable in rule_set.inputs:
        antecedent = control.Antecedent(input_universe(variable), variable.name)
        for term in variable.terms:
            antecedent[term.label] = skfuzzy.trapmf(antecedent.universe, list(term.shape.points))
        variables[variable.name] = antecedent
    for variable in rule_set.outputs:
        consequent = control.Consequent(output_universe(variable, output_resolution),
                                        variable.name, defuzzify_method="centroid")
        for term in variable.terms:
            consequent[term.label] = skfuzzy.trapmf(consequent.universe, list(term.shape.points))
        variables[variable.name] = consequent
    rules = []
    for rule in rule_set.rules:
        clauses = [functools.reduce(operator.or_, [variables[c.variable][label]
                                                   for label in c.labels]) for c in rule.when]
        antecedent = functools.reduce(operator.and_, clauses)
        rules.append(control.Rule(antecedent, [variables[c.variable][c.label] for c in rule.then],
                                  label=rule.id))
    system = _OrderedControlSystem(rules)
    # cache=False: each compute clears its state, so memory stays flat over any number of tasks.
    return control.ControlSystemSimulation(system, cache=False, lenient=True)
