"""The `magarro` command line.

It lives at the top layer (agents/) so that no import runs upward: the platform's own commands
(`up`, `trace`) are defined in `magarro.platform` and only registered here.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="magarro", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for register in _command_modules():
        register(commands)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)


def _command_modules():
    """Each sub-command module exposes `register(subparsers)` that sets `run` as a default."""
    registered = []
    for name in ("magarro.platform.commands", "magarro.render.commands", "magarro.agents.commands"):
        try:
            module = __import__(name, fromlist=["register"])
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue
        registered.append(module.register)
    return registered


if __name__ == "__main__":
    sys.exit(main())
