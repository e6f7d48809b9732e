"""The `magarro` command line.

It lives at the top layer (agents/) so that no import runs upward: the platform's own commands
(`up`, `trace`) are defined in `magarro.platform` and only registered here.
"""

from __future__ import annotations

import argparse
import sys


# Each module exposes `register(subparsers)`; a sub-command sets `run(args) -> int` as its default.
# Registration must stay cheap: import Mitsuba, SPADE and friends inside `run`, not at module top.
COMMAND_MODULES = (
    "magarro.platform.launcher",        # up, demo (platform demonstration)
    "magarro.platform.trace_commands",  # trace view | show | check
    "magarro.rules.commands",           # rules check | export-fcl
    "magarro.agents.commands.render",   # render (through the agents, or --local)
    "magarro.agents.commands.serve",    # serve (keep a render farm running)
    "magarro.agents.commands.agent",    # agent (one render agent process)
    "magarro.agents.commands.submit",   # submit (queue a work on a served farm)
    "magarro.agents.commands.status",   # status [--watch]
    "magarro.agents.commands.control",  # cancel, pause, resume, retry
    "magarro.agents.commands.upgrade",  # upgrade (a Mitsuba 0.x scene)
    "magarro.agents.commands.cache",    # cache clean | show
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="magarro", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for register in _command_modules():
        register(commands)
    args = parser.parse_args(argv)
    return int(args.run(args) or 0)


def _command_modules():
    registered = []
    for name in COMMAND_MODULES:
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
