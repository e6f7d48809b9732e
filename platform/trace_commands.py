"""`magarro trace view | show | check | live`: the platform's trace tools on the command line.

- `view TRACE -o trace.html`: the self-contained sequence-diagram page.
- `show TRACE [--conversation ID]`: the same sequence as text.
- `check TRACE`: every conversation replayed through its protocol table; exit status 1 when any
  violation is found, 2 when the trace cannot be read.
- `live TRACE [--port N]`: the viewer served on loopback, following the file as it grows.

Registration is cheap: the modules doing the work are imported inside each command.
"""

from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    trace = subparsers.add_parser("trace", help="view, show and check ACL message traces",
                                  description=__doc__.splitlines()[0])
    commands = trace.add_subparsers(dest="trace_command", required=True)

    view = commands.add_parser("view", help="write the trace as a self-contained HTML page")
    view.add_argument("trace", help="trace file (JSON Lines)")
    view.add_argument("-o", "--output", default="trace.html", help="page to write")
    view.add_argument("--title", help="title of the page")
    view.set_defaults(run=run_view)

    show = commands.add_parser("show", help="print the trace as a text sequence diagram")
    show.add_argument("trace", help="trace file (JSON Lines)")
    show.add_argument("--conversation", help="only this conversation-id")
    show.add_argument("--agent", help="only messages sent or received by this agent")
    show.add_argument("--protocol", help="only this protocol")
    show.add_argument("--format", choices=("auto", "diagram", "list"), default="auto",
                      help="diagram when the agents fit the terminal (default), or list")
    show.set_defaults(run=run_show)

    check = commands.add_parser("check", help="check every conversation against its protocol")
    check.add_argument("trace", help="trace file (JSON Lines)")
    check.add_argument("--allow-open", action="store_true",
                       help="do not report conversations still open at the end of the trace")
    check.add_argument("--json", action="store_true", help="violations as JSON Lines")
    check.set_defaults(run=run_check)

    live = commands.add_parser("live", help="serve the viewer live on loopback")
    live.add_argument("trace", help="trace file (JSON Lines), followed as it grows")
    live.add_argument("--host", default="127.0.0.1")
    live.add_argument("--port", type=int, default=0, help="0 picks a free port")
    live.set_defaults(run=run_live)


def _read(path: str):
    from magarro.platform.trace_messages import TraceError, read_trace

    try:
        return read_trace(path)
    except TraceError as error:
        print(f"magarro trace: {error}", file=sys.stderr)
        return None


def run_view(args: argparse.Namespace) -> int:
    from pathlib import Path

    from magarro.platform.trace_check import check_trace
    from magarro.platform.trace_view import render_html

    trace = _read(args.trace)
    if trace is None:
        return 2
    report = check_trace(trace)
    page = render_html(trace, title=args.title or f"ACL trace: {Path(args.trace).name}",
                       report=report)
    try:
        Path(args.output).write_text(page, encoding="utf-8")
    except OSError as error:
        print(f"magarro trace view: cannot write {args.output}: {error.strerror}",
              file=sys.stderr)
        return 2
    print(f"{args.output}: {len(trace.messages)} messages, "
          f"{len({v.msg_id for v in report.violations if v.msg_id})} with violations")
    return 0


def run_show(args: argparse.Namespace) -> int:
    import shutil

    from magarro.platform.trace_check import check_trace
    from magarro.platform.trace_text import render_text

    trace = _read(args.trace)
    if trace is None:
        return 2
    marks: dict = {}
    for violation in check_trace(trace).violations:
        marks.setdefault(violation.msg_id, []).append(violation)
    messages = [m for m in trace.messages
                if (not args.conversation or m.conversation_id == args.conversation)
                and (not args.agent or args.agent in (m.sender, *m.receivers)
                     or args.agent in (m.sender.split("@")[0],
                                       *(r.split("@")[0] for r in m.receivers)))
                and (not args.protocol or m.protocol == args.protocol)]
    if not messages:
        print("no message matches", file=sys.stderr)
        return 1 if (args.conversation or args.agent or args.protocol) else 0
    width = shutil.get_terminal_size((120, 40)).columns
    for line in render_text(messages, marks, form=args.format, width=width):
        print(line)
    return 0


def run_check(args: argparse.Namespace) -> int:
    import json

    from magarro.platform.trace_check import check_trace

    trace = _read(args.trace)
    if trace is None:
        return 2
    report = check_trace(trace, include_open=not args.allow_open)
    by_id = {m.msg_id: m for m in trace.messages}
    for violation in report.violations:
        if args.json:
            print(json.dumps(violation.to_json()))
        else:
            print(violation.describe(by_id))
    summary = (f"{len(trace.messages)} messages, {report.conversations} conversations, "
               f"{report.checked_messages} checked against their protocol, "
               f"{report.unchecked_messages} outside any protocol: "
               f"{len(report.violations)} violation{'s' if len(report.violations) != 1 else ''}")
    print(summary, file=sys.stderr if args.json else sys.stdout)
    return 0 if report.ok else 1


def run_live(args: argparse.Namespace) -> int:
    import asyncio

    from magarro.platform.trace_live import serve_live

    async def main() -> None:
        server = await serve_live(args.trace, host=args.host, port=args.port)
        print(f"live trace viewer at {server.url} (Ctrl-C stops)", flush=True)
        try:
            await asyncio.Event().wait()
        finally:
            await server.close()

    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        pass
    except OSError as error:
        print(f"magarro trace live: {error.strerror or error}", file=sys.stderr)
        return 2
    return 0
