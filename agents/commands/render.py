"""`magarro render SCENE -o OUT.png`: render through the agents (or `--local`, in this process).

This module holds the command's options and picks its path: `--local` renders in this process
(`magarro.agents.commands.render_local`), `--detach` queues the work on a served farm
(`magarro.agents.commands.submit`), anything else goes through the agents
(`magarro.agents.commands.render_farm`).

Every option is checked before anything starts (`magarro.agents.render_options`: exit 2, one
line per problem). Exit status: 0 done, 1 the work or a write failed, 2 bad input or a platform
that cannot start or was lost, 130/143 stopped by SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from magarro.agents.commands.agent import tag
from magarro.agents.render_options import LOCAL_ONLY
from magarro.agents.work_settings import LEVELS, rule_choice


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "render", help="render a scene through the agents (or --local, in this process)")
    parser.add_argument("scene", help="built-in scene name (cornell, hetero) or a Mitsuba XML "
                                      "file")
    parser.add_argument("--local", action="store_true",
                        help="render in this process, without agents")
    parser.add_argument("-o", "--output", type=Path, required=True,
                        help="output PNG (EXR and JSON beside it)")
    parser.add_argument("--width", type=int)
    parser.add_argument("--height", type=int)
    parser.add_argument("--spp", type=int, help="samples per pixel (default: the scene's "
                                                "baseline)")
    parser.add_argument("--max-depth", type=int, help="path depth (default: the scene's "
                                                      "baseline)")
    parser.add_argument("--level", type=int, default=3, choices=(1, 2, 3),
                        help="partitioning level")
    parser.add_argument("--tasks", type=int, default=16, help="about how many tasks")
    for flag, default, meaning in LOCAL_ONLY:
        parser.add_argument(flag, type=int, help=f"with --local: {meaning} (default {default}; "
                                                 "through the agents: refused)")
    parser.add_argument("--variant", help="Mitsuba variant (default: llvm_ad_rgb, else "
                                          "scalar_rgb; env MAGARRO_VARIANT)")
    parser.add_argument("--reference", type=Path,
                        help="reference image (EXR or .npy) to report error against")
    parser.add_argument("--reference-spp", type=int,
                        help="spp of the cached reference render when no --reference")
    parser.add_argument("--no-reference", action="store_true", help="report no error")
    parser.add_argument("--cache-dir", type=Path,
                        help="folder of cached references (default: MAGARRO_CACHE_DIR)")
    parser.add_argument("--agents", type=int,
                        help="render agent processes to start on this machine (default 1, "
                             "using all its cores; with --xmpp 0: the agents already connected "
                             "render)")
    parser.add_argument("--threads", type=int, help="CPU threads for all agents together")
    parser.add_argument("--opt", choices=LEVELS, default="N", help="optimisation level")
    parser.add_argument("--xmpp", metavar="HOST[:PORT]",
                        help="join the platform served there (`magarro serve`) and its agents")
    parser.add_argument("--ams", help="the AMS's JID on --xmpp (default ams@HOST)")
    _token_options(parser)
    parser.add_argument("--rules", default="samples", metavar="samples|paper|FILE",
                        help="samples (default): samples per task where they lower the error "
                             "most, the scene's depth (unbiased); paper: the paper's fuzzy rules "
                             "(fewer samples and less depth, bands: biased); FILE: a fuzzy rule "
                             "file used as the paper's")
    parser.add_argument("--time", type=float, metavar="SECONDS", dest="time_budget",
                        help="wall-time budget of the work (from its request to the image)")
    parser.add_argument("--target-error", type=float, metavar="RELMSE",
                        help="stop at this relMSE, estimated from the samples' own variance")
    parser.add_argument("--require-tag", action="append", default=[], type=tag, metavar="TAG",
                        help="only agents advertising this tag render the work (repeatable; "
                             "with --xmpp: `magarro agent --tag TAG`); it waits for one")
    parser.add_argument("--require-variant", type=backend, metavar="VARIANT",
                        help="only agents running this variant render the work: a backend "
                             "(llvm, scalar, cuda) or a full name (llvm_ad_rgb)")
    parser.add_argument("--state", type=Path,
                        help="folder of the Blackboard, Repository and Master state (a rerun "
                             "with the same state and work renders nothing twice)")
    parser.add_argument("--timeout", type=float, default=24 * 3600.0, help="seconds to wait")
    parser.add_argument("--live", action="store_true",
                        help="serve the live ACL trace viewer on a loopback port while it runs")
    parser.add_argument("--asset-dir", type=Path, action="append", default=[],
                        help="a folder outside the scene's folder whose files the scene may "
                             "read and the agents receive (repeatable)")
    parser.add_argument("--baseline-run", action="store_true",
                        help="also render the unoptimised image in this process (plain Mitsuba, "
                             "the scene's settings) and report time saved and error paid")
    parser.add_argument("--detach", action="store_true",
                        help="with --xmpp: queue the work on the served farm, print its id and "
                             "return (`magarro status ID`); the Master writes its image")
    from magarro.agents.commands.submit import add_work_arguments

    add_work_arguments(parser)
    parser.set_defaults(run=run)


def backend(text: str) -> str:
    """An argparse type: a Mitsuba backend or variant name, as a requirement names it."""
    import re

    if not re.fullmatch(r"(scalar|llvm|cuda)(_[a-z_]+)?", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a variant: scalar, llvm or cuda, or "
                                         "a full name such as llvm_ad_rgb")
    return text


def _token_options(parser) -> None:
    parser.add_argument("--ca-file", type=Path, help="the --xmpp server's certificate (PEM, "
                        "`magarro serve` prints it): verify the server with it")
    parser.add_argument("--token", help="the served farm's join token, with --xmpp (visible to "
                                        "`ps`: prefer --token-file or $MAGARRO_JOIN_TOKEN)")
    parser.add_argument("--token-file", type=Path,
                        help="owner-only file holding the join token (`magarro serve` names it)")


def run(args: argparse.Namespace) -> int:
    from magarro.agents.render_options import OptionError, check_render, local_only_problems

    if not args.local and (refused := local_only_problems(args)):
        print(f"magarro render: {'; '.join(refused)}", file=sys.stderr)
        return 2
    if args.detach:
        from magarro.agents.commands.submit import submit_detached

        return submit_detached(args)
    if args.frames:
        print("magarro render: --frames renders a frame range through the queue: use "
              "--xmpp ... --detach, or `magarro submit`", file=sys.stderr)
        return 2
    try:
        check_render(args)
    except OptionError as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 2
    try:
        args.rule_set, args.rule_file = rule_choice(str(args.rules))
    except ValueError as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 2
    if args.local:
        from magarro.agents.commands.render_local import run_local

        return run_local(args)
    from magarro.agents.commands.render_farm import render_through_agents
    from magarro.platform.launcher import _run_async

    return _run_async(lambda: render_through_agents(args), name="magarro render")
