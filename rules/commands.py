"""`magarro rules`: check a rule file, export it to IEC 61131-7 FCL, evaluate one task.

    magarro rules check FILE                 validate; prints a summary, exit 1 with the problems
    magarro rules export-fcl FILE -o OUT     write FCL (stdout without -o)
    magarro rules eval FILE C=0.9 Nd=0.1 S=16384 Op=4 [--spp 1024 --max-depth 8]

Registration is cheap: the engine (and scikit-fuzzy) is imported inside the commands.
"""

from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    parser = subparsers.add_parser("rules", help="fuzzy rule files: check, export to FCL, evaluate")
    commands = parser.add_subparsers(dest="rules_command", required=True)
    check = commands.add_parser("check", help="validate a rule file")
    check.add_argument("file")
    check.set_defaults(run=_check)
    export = commands.add_parser("export-fcl", help="write the rule set as IEC 61131-7 FCL")
    export.add_argument("file")
    export.add_argument("-o", "--output", help="FCL file to write (default: stdout)")
    export.set_defaults(run=_export)
    evaluate = commands.add_parser("eval", help="evaluate one task and show the settings chosen")
    evaluate.add_argument("file")
    evaluate.add_argument("inputs", nargs="+", metavar="NAME=VALUE")
    evaluate.add_argument("--spp", type=int, default=1024, help="the scene's samples per pixel")
    evaluate.add_argument("--max-depth", type=int, default=8, help="the scene's max_depth")
    evaluate.set_defaults(run=_eval)


def _load(path: str):
    from magarro.rules.rule_file import RuleFileError, load_rule_set

    try:
        return load_rule_set(path)
    except RuleFileError as error:
        print(f"{error.source}: {len(error.problems)} problem(s)", file=sys.stderr)
        for problem in error.problems:
            print(f"  {problem}", file=sys.stderr)
        return None


def _check(args: argparse.Namespace) -> int:
    rule_set = _load(args.file)
    if rule_set is None:
        return 1
    print(f"{args.file}: OK: inputs {', '.join(rule_set.input_names)}; outputs "
          f"{', '.join(rule_set.output_names)}; {len(rule_set.rules)} rules; every input "
          f"covered and every output fired everywhere")
    return 0


def _export(args: argparse.Namespace) -> int:
    from magarro.rules.fcl import to_fcl

    rule_set = _load(args.file)
    if rule_set is None:
        return 1
    text = to_fcl(rule_set)
    if args.output in (None, "-"):
        sys.stdout.write(text)
        return 0
    try:
        with open(args.output, "w", encoding="utf-8") as out:
            out.write(text)
    except OSError as error:
        print(f"cannot write {args.output}: {error}", file=sys.stderr)
        return 1
    print(f"wrote {args.output} ({len(rule_set.rules)} rules)")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from magarro.rules.engine import FuzzyEngine, InputError
    from magarro.rules.render_settings import task_settings
    from magarro.ontology.baseline import Baseline

    rule_set = _load(args.file)
    if rule_set is None:
        return 1
    inputs = {}
    for item in args.inputs:
        name, sep, value = item.partition("=")
        try:
            inputs[name] = float(value) if sep else None
        except ValueError:
            inputs[name] = value
    try:
        baseline = Baseline(max_depth=args.max_depth, spp=args.spp)
        evaluation = FuzzyEngine(rule_set).evaluate(inputs)
        settings = task_settings(evaluation, rule_set, baseline)
    except (InputError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for name, value in evaluation.outputs:
        print(f"{name} = {value:.4f} ({evaluation.label(name)})")
    print(f"max_depth={settings.max_depth} rr_depth={settings.rr_depth} spp={settings.spp} "
          f"band_px={settings.band_px}")
    print("fired: " + ", ".join(f"{rule_id} {degree:.2f}" for rule_id, degree in evaluation.fired))
    for clipped in evaluation.clipped:
        print(f"clipped: {clipped.name} {clipped.given:g} -> {clipped.used:g}")
    if evaluation.defaulted:
        print(f"no rule fired for {', '.join(evaluation.defaulted)}: default used")
    return 0
