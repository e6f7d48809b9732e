"""`magarro rules check | export-fcl | eval`, through the real command line entry point."""

from magarro.agents.cli import main
from magarro.rules.expert import PATHTRACING_RULES


def test_rules_check__shipped_set__ok_exit_0(capsys):
    assert main(["rules", "check", str(PATHTRACING_RULES)]) == 0
    assert "28 rules" in capsys.readouterr().out


def test_rules_check__broken_file__exit_1_and_every_problem_listed(tmp_path, capsys):
    broken = tmp_path / "broken.rules"
    text = PATHTRACING_RULES.read_text().replace("Op IS VB THEN Ls IS VS", "Op IS XX THEN Ls IS VS")
    broken.write_text(text.replace("N   0.25  0.35  0.45  0.55", "N   0.35  0.25  0.45  0.55", 1))
    assert main(["rules", "check", str(broken)]) == 1
    err = capsys.readouterr().err
    assert "rule R1: Op has no term XX" in err and "C term N: trapezoid 0.35 0.25" in err


def test_rules_export_fcl__writes_file(tmp_path, capsys):
    out = tmp_path / "pathtracing.fcl"
    assert main(["rules", "export-fcl", str(PATHTRACING_RULES), "-o", str(out)]) == 0
    assert out.read_text().startswith("(* pathtracing") and "RULE 28 :" in out.read_text()


def test_rules_eval__glass_at_vb__prints_settings_and_fired_rules(capsys):
    assert main(["rules", "eval", str(PATHTRACING_RULES), "C=0.9", "Nd=0.02", "S=16384",
                 "Op=4"]) == 0
    out = capsys.readouterr().out
    assert "max_depth=3 rr_depth=3 spp=128 band_px=0" in out and "fired: R1 1.00" in out


def test_rules_eval__nan_or_text_input__exit_2_with_message(capsys):
    assert main(["rules", "eval", str(PATHTRACING_RULES), "C=nan", "Nd=0", "S=1", "Op=0"]) == 2
    assert main(["rules", "eval", str(PATHTRACING_RULES), "C=high", "Nd=0", "S=1", "Op=0"]) == 2
    err = capsys.readouterr().err
    assert "input C must be finite" in err and "must be a real number, got str 'high'" in err
