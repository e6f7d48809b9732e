"""The CLI table (agents/cli.py): every command module is loaded by it, each command is defined
by one module, and registering them all imports neither Mitsuba nor SPADE."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from magarro.agents.cli import COMMAND_MODULES

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = {"agents": "magarro.agents", "platform": "magarro.platform", "rules": "magarro.rules",
           "render": "magarro.render", "scenes": "magarro.scenes"}


def _modules_with_register() -> set[str]:
    found = set()
    for folder, package in FOLDERS.items():
        for path in (ROOT / folder).rglob("*.py"):
            tree = ast.parse(path.read_text())
            if any(isinstance(n, ast.FunctionDef) and n.name == "register" for n in tree.body):
                parts = path.relative_to(ROOT / folder).with_suffix("").parts
                found.add(".".join([package, *parts]))
    return found


def test_cli_table__every_module_with_a_register__is_loaded_by_the_cli():
    # a command module the CLI never loads is dead code that looks alive
    assert _modules_with_register() == set(COMMAND_MODULES)


def test_cli_table__each_command__defined_by_one_module():
    import argparse

    owners: dict[str, list[str]] = {}
    for name in COMMAND_MODULES:
        parser = argparse.ArgumentParser()
        commands = parser.add_subparsers()
        __import__(name, fromlist=["register"]).register(commands)
        for command in commands.choices:
            owners.setdefault(command, []).append(name)
    assert {c: o for c, o in owners.items() if len(o) > 1} == {}
    assert {"render", "serve", "agent", "submit", "status", "cancel", "upgrade", "cache"} <= \
        set(owners)


def test_cli_table__registering_every_command__imports_no_mitsuba_nor_spade():
    code = ("import sys, argparse; from magarro.agents.cli import _command_modules; "
            "p = argparse.ArgumentParser(); s = p.add_subparsers(); "
            "[r(s) for r in _command_modules()]; "
            "print(sorted(m for m in ('mitsuba', 'drjit', 'spade', 'aiohttp') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
