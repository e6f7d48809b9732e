"""Load-time validation: each fault is an error naming the rule, term or variable (and line)."""

import pytest

from magarro.rules.rule_file import RuleFileError, load_rule_set, parse_rule_set
from magarro.rules.validation import validate

BASE = """\
input C 0 1 : complexity
  Lo 0 0 0.4 0.6
  Hi 0.4 0.6 1 1
input Op 0 4 : level
  Low 0 0 1 3
  High 1 3 4 4
output Ls 0 1 default Hi : samples
  Lo 0 0 0.4 0.6
  Hi 0.4 0.6 1 1
rule R1: IF C IS Lo THEN Ls IS Hi
  because: simple zones keep samples
rule R2: IF C IS Hi AND Op IS {Low,High} THEN Ls IS Lo
  because: complex zones lose samples
"""


def check(text: str) -> None:
    validate(parse_rule_set(text, source="t.rules"))


def test_validate__base_set__passes():
    check(BASE)


@pytest.mark.parametrize("edit, message", [
    (("IF C IS Lo THEN", "IF X IS Lo THEN"), r"line 10: rule R1: unknown input X"),
    (("IF C IS Lo THEN", "IF C IS Mid THEN"), r"rule R1: C has no term Mid \(it has Lo, Hi\)"),
    (("THEN Ls IS Hi", "THEN Ls IS Max"), r"rule R1: Ls has no term Max"),
    (("THEN Ls IS Hi", "THEN Rl IS Hi"), r"rule R1: unknown output Rl"),
    (("IF C IS Lo THEN", "IF Ls IS Lo THEN"), r"rule R1: Ls is an output, not an input"),
    (("IF C IS Lo THEN", "IF C IS Lo AND C IS Hi THEN"), r"rule R1: input C appears twice"),
    (("rule R2:", "rule R1:"), r"line 12: rule R1: id already used on line 10"),
    (("default Hi", "default Top"), r"output Ls: default Top is not one of its terms"),
    (("default Hi ", ""), r"output Ls needs 'default LABEL'"),
])
def test_validate__bad_names__error_names_rule_or_term(edit, message):
    with pytest.raises(RuleFileError, match=message):
        check(BASE.replace(*edit))


@pytest.mark.parametrize("edit, message", [
    (("Hi 0.4 0.6 1 1\ninput", "Hi 0.6 0.4 1 1\ninput"),
     r"line 3: C term Hi: trapezoid 0.6 0.4 1 1 is not ordered"),
    (("Hi 0.4 0.6 1 1\ninput", "Hi 0.4 0.6 1 1.5\ninput"), r"C term Hi: trapezoid 0.4..1.5 leaves"),
    (("Hi 0.4 0.6 1 1\ninput", "Hi 0.5 0.5 1 1\ninput"), r"C term Hi: vertical left edge at 0.5"),
    (("  Lo 0 0 0.4 0.6\n  Hi 0.4 0.6 1 1\nrule",
      "  Hi 0.4 0.6 1 1\n  Lo 0 0 0.4 0.6\nrule"), r"output Ls term Lo .* must lie above Hi"),
])
def test_validate__bad_trapezoid__error_names_term(edit, message):
    with pytest.raises(RuleFileError, match=message):
        check(BASE.replace(*edit, 1))


def test_validate__gap_in_input_coverage__error_gives_the_uncovered_interval():
    # Lo ends at 0.3, Hi starts at 0.5: nothing covers [0.3, 0.5]
    text = BASE.replace("Lo 0 0 0.4 0.6\n  Hi 0.4 0.6 1 1\ninput",
                        "Lo 0 0 0.2 0.3\n  Hi 0.5 0.6 1 1\ninput")
    with pytest.raises(RuleFileError, match=r"input C: no term covers \[0.3, 0.5\]"):
        check(text)


def test_validate__terms_touching_at_one_point__that_point_is_a_gap():
    text = BASE.replace("Lo 0 0 0.4 0.6\n  Hi 0.4 0.6 1 1\ninput",
                        "Lo 0 0 0.2 0.5\n  Hi 0.5 0.6 1 1\ninput")
    with pytest.raises(RuleFileError, match=r"input C: no term covers 0.5$"):
        check(text)


def test_validate__input_region_no_rule_covers__error_names_output_and_region():
    # R2 now needs Op High: complex zones at a low level fire nothing for Ls
    text = BASE.replace("Op IS {Low,High}", "Op IS High")
    with pytest.raises(RuleFileError) as error:
        check(text)
    (problem,) = error.value.problems
    assert "output Ls is left unfired" in problem and "Op=0 (Low)" in problem and "(Hi)" in problem


def test_validate__output_no_rule_concludes__error_names_output():
    text = BASE + "output Rl 0 1 default Hi : depth\n  Lo 0 0 0.4 0.6\n  Hi 0.4 0.6 1 1\n"
    with pytest.raises(RuleFileError, match=r"no rule concludes output Rl"):
        check(text)


def test_load__missing_file__rule_file_error_not_oserror(tmp_path):
    with pytest.raises(RuleFileError, match="cannot read"):
        load_rule_set(tmp_path / "absent.rules")
