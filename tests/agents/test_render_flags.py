"""`magarro render --rules samples|paper|FILE`, `--time`, `--target-error`: checked up front."""

import argparse

import pytest

from magarro.agents.work_settings import rule_choice
from magarro.agents.render_options import OptionError, check_render


def _args(tmp_path, **overrides) -> argparse.Namespace:
    values = dict(agents=None, threads=None, xmpp=None, width=None, height=None, spp=None,
                  max_depth=None, tasks=16, min_size=None, band=None, reference_spp=None, timeout=60.0,
                  rules="samples", reference=None, output=tmp_path / "o.png", state=None,
                  time_budget=None, target_error=None)
    values.update(overrides)
    return argparse.Namespace(**values)


def test_rule_choice__names_and_files__rule_set_and_agents_file(tmp_path):
    assert rule_choice("samples") == ("samples", None)
    assert rule_choice("paper") == ("paper", None)
    rules = tmp_path / "mine.rules"
    rules.write_text("")
    assert rule_choice(str(rules)) == ("paper", rules)       # a fuzzy file: the paper's way
    with pytest.raises(ValueError, match="neither samples, paper nor a rule file"):
        rule_choice(str(tmp_path / "missing.rules"))


@pytest.mark.parametrize("overrides, expected", [
    ({"time_budget": -1.0}, "--time -1.0: expected a positive number"),
    ({"time_budget": float("inf")}, "--time inf"),
    ({"target_error": 0.0}, "--target-error 0.0: expected a positive number"),
    ({"rules": "fancy"}, "--rules fancy: no such file (nor a rule set: samples, paper)"),
])
def test_check_render__bad_budget_or_rules__refused_naming_it(tmp_path, overrides, expected):
    with pytest.raises(OptionError, match=None) as error:
        check_render(_args(tmp_path, **overrides))
    assert expected in str(error.value)


def test_check_render__rule_sets_and_budgets__accepted(tmp_path):
    for rules in ("samples", "paper"):
        check_render(_args(tmp_path, rules=rules, time_budget=60.0, target_error=0.002))
