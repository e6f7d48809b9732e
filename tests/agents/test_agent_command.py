"""`magarro agent`: its options, and the clear errors it exits with before connecting."""

import argparse

import pytest

from magarro.agents.commands import agent as agent_command


def _parse(*argv):
    parser = argparse.ArgumentParser()
    agent_command.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(["agent", *argv])


def test_agent_command__options__defaults_from_the_platform_convention():
    args = _parse("--xmpp", "localhost:5999", "--name", "render-7", "--threads", "2")
    assert (args.name, args.threads, args.password, args.rules, args.lease) == (
        "render-7", 2, None, None, 60.0)
    assert args.run is agent_command.run


def test_agent_command__no_xmpp__usage_error():
    with pytest.raises(SystemExit):
        _parse("--name", "render-1")


@pytest.mark.parametrize("argv, message", [
    (("--xmpp", "localhost:99999"), "port"),
    (("--xmpp", "localhost:5999", "--threads", "0"), "--threads"),
])
def test_agent_command__bad_option__exit_2_with_one_line(argv, message, capsys):
    assert agent_command.run(_parse(*argv)) == agent_command.EXIT_JOIN_FAILED
    assert message in capsys.readouterr().err
