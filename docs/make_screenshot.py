"""Draw docs/trace-viewer.png: the trace viewer on a platform trace, in headless Chromium.

    .venv/bin/python docs/make_screenshot.py [--trace TRACE] [--select MSG_ID] [--out PNG]

Without --trace it uses tests/trace/data/platform_run.jsonl, a run written by the platform's
recorder (AMS and DF registration, a DF subscription and search, three contract-net rounds, one
of them ending in a failure, a blackboard query). The message shown in the side panel is
--select, or else the first `failure`, or else the first `propose`. Needs Debian's chromium; runs
it with no network, a throw-away profile and its own process group.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_TRACE = ROOT / "tests" / "trace" / "data" / "platform_run.jsonl"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--disable-extensions", "--no-default-browser-check"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trace", type=Path, default=DEFAULT_TRACE)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "trace-viewer.png")
    parser.add_argument("--select", help="msg_id of the message shown in the side panel")
    parser.add_argument("--size", default="1500,860", help="window size WIDTH,HEIGHT")
    args = parser.parse_args(argv)

    from magarro.platform.trace_check import check_trace
    from magarro.platform.trace_messages import TraceError, read_trace
    from magarro.platform.trace_view import render_html

    chromium = shutil.which("chromium")
    if chromium is None:
        print("chromium is not installed (apt-get install chromium)", file=sys.stderr)
        return 2
    try:
        trace = read_trace(args.trace)
    except TraceError as error:
        print(error, file=sys.stderr)
        return 2
    selected = args.select or next(
        (m.msg_id for kind in ("failure", "propose") for m in trace.messages
         if m.performative == kind), "")
    with tempfile.TemporaryDirectory(prefix="magarro-shot-") as folder:
        page = Path(folder) / "trace.html"
        page.write_text(render_html(trace, title=f"ACL trace: {args.trace.name}",
                                    report=check_trace(trace)), encoding="utf-8")
        out = args.out.resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        process = subprocess.Popen(
            [chromium, *FLAGS, f"--user-data-dir={folder}/profile", f"--window-size={args.size}",
             f"--screenshot={out}", f"{page.as_uri()}#msg={selected}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            code = process.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            print("chromium did not finish the screenshot in 60 s", file=sys.stderr)
            return 1
    if code != 0 or not out.exists():
        print(f"chromium exited with {code} and no screenshot", file=sys.stderr)
        return 1
    print(f"{out}: {len(trace.messages)} messages from {args.trace}, showing {selected}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
