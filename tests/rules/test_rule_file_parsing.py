"""The text format: what parses, and syntax errors reported with their line."""

import pytest

from magarro.rules.rule_file import RuleFileError, parse_rule_set

GOOD = """
input C 0 1 : complexity   # a comment
  Lo 0 0 0.4 0.6
  Hi 0.4 0.6 1 1
output Ls 0 1 default Hi : samples
  Lo 0 0 0.4 0.6
  Hi 0.4 0.6 1 1
rule R1: IF C IS {Lo, Hi} THEN Ls IS Hi
  because: always keep samples
"""


def test_parse__paper_notation_with_label_set__clause_holds_both_labels():
    rule_set = parse_rule_set(GOOD)
    (rule,) = rule_set.rules
    assert rule.when[0].variable == "C" and rule.when[0].labels == ("Lo", "Hi")
    assert rule.then[0].label == "Hi" and rule.reason == "always keep samples"
    assert rule_set.outputs[0].default == "Hi" and rule_set.inputs[0].description == "complexity"


def test_parse__rule_without_reason__error_names_rule_and_line():
    text = GOOD.replace("  because: always keep samples\n", "")
    with pytest.raises(RuleFileError, match=r"line 8: rule R1 has no 'because:' line"):
        parse_rule_set(text)


@pytest.mark.parametrize("bad, message", [
    ("rule R1: IF C IS Lo OR C IS Hi THEN Ls IS Hi", r"use a set 'VAR IS \{A,B\}' instead of OR"),
    ("rule R1: IF C = Lo THEN Ls IS Hi", r"cannot read clause 'C = Lo'"),
    ("rule R1: IF C IS Lo THEN Ls IS {Lo,Hi}", r"cannot read conclusion"),
    ("rulez R1: IF C IS Lo THEN Ls IS Hi", r"cannot read 'rulez"),
])
def test_parse__malformed_rule__error_says_what_was_expected(bad, message):
    text = GOOD.replace("rule R1: IF C IS {Lo, Hi} THEN Ls IS Hi", bad)
    with pytest.raises(RuleFileError, match=message):
        parse_rule_set(text)


def test_parse__term_with_non_number__error_names_line_and_word():
    with pytest.raises(RuleFileError, match=r"line 4: 'x' is not a number"):
        parse_rule_set(GOOD.replace("Hi 0.4 0.6 1 1", "Hi 0.4 x 1 1", 1))


def test_parse__several_problems__all_reported_at_once():
    text = GOOD.replace("Hi 0.4 0.6 1 1", "Hi 0.4 nan 1 1", 1).replace("because: always", "why")
    with pytest.raises(RuleFileError) as error:
        parse_rule_set(text)
    assert len(error.value.problems) == 3  # not finite, bad line under rule, no reason
