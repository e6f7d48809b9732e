"""`magarro upgrade OLD.xml -o NEW.xml`: a Mitsuba 0.x scene rewritten for Mitsuba 3.

`<lookAt>` and camelCase names become Mitsuba 3's (`magarro.scenes.upgrade`); the result is
test-loaded, and a scene Mitsuba 3 still refuses is written with the reason (exit 1).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers) -> None:
    upgrade = subparsers.add_parser(
        "upgrade", help="rewrite a Mitsuba 0.x scene for Mitsuba 3 (<lookAt>, camelCase names)")
    upgrade.add_argument("scene", type=Path, help="the old scene (XML)")
    upgrade.add_argument("-o", "--output", type=Path, required=True, help="the upgraded scene")
    upgrade.add_argument("--variant", help="Mitsuba variant to test-load it with")
    upgrade.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from magarro.scenes.upgrade import UpgradeError, upgrade_file

    try:
        result = upgrade_file(args.scene, args.output, variant=args.variant)
    except (UpgradeError, OSError) as error:
        print(f"magarro upgrade: {error}", file=sys.stderr)
        return 1
    for change in result.changes:
        print(f"  {change}")
    if result.problem:
        print(f"magarro upgrade: wrote {args.output}, but Mitsuba 3 refuses it; change this by "
              f"hand: {result.problem}", file=sys.stderr)
        return 1
    print(f"{args.output}: loads in Mitsuba 3 ({len(result.changes)} changes)")
    return 0
