"""The sequence-diagram viewer: one self-contained HTML page drawn from an ACL trace.

The page (`trace_viewer.html`, beside this module) embeds the trace as JSON and draws it in the
browser: agents as lifelines, one arrow per message labelled with its performative and coloured by
protocol, conversations grouped and foldable, filters by agent, protocol, conversation and time,
and the checker's violations marked on the messages they concern. Only the rows in view are
drawn, so tens of thousands of messages stay responsive. The page loads nothing from the network.
"""

from __future__ import annotations

import json
from pathlib import Path

from magarro.platform.trace_check import CheckReport, check_trace
from magarro.platform.trace_messages import Trace, read_trace

_PLACEHOLDER = "/*__TRACE_DATA__*/"


def viewer_template() -> str:
    # Beside this module (package data); importlib.resources cannot read a namespace portion.
    return Path(__file__).with_name("trace_viewer.html").read_text("utf-8")


def violations_by_message(report: CheckReport) -> dict[str, list[dict]]:
    marked: dict[str, list[dict]] = {}
    for violation in report.violations:
        if violation.msg_id:
            marked.setdefault(violation.msg_id, []).append(
                {"kind": str(violation.kind), "detail": violation.detail})
    return marked


def embed_json(data: object) -> str:
    """JSON safe inside a <script> element: no '<' can close it or open a comment."""
    text = json.dumps(data, ensure_ascii=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


def render_page(data: dict) -> str:
    template = viewer_template()
    if _PLACEHOLDER not in template:
        raise RuntimeError("trace_viewer.html lost its data placeholder")
    return template.replace(_PLACEHOLDER, embed_json(data), 1)


def render_html(trace: Trace, *, title: str = "ACL trace",
                report: CheckReport | None = None) -> str:
    """The viewer page for a whole trace, its violations marked."""
    report = check_trace(trace) if report is None else report
    return render_page({
        "title": title,
        "messages": [message.to_json() for message in trace.messages],
        "violations": violations_by_message(report),
        "problems": [{"line": p.line, "reason": p.reason} for p in trace.problems],
    })


def write_view(trace_path: str | Path, out_path: str | Path, *, title: str | None = None) -> int:
    """Write the viewer page of a trace file; returns the number of messages drawn."""
    trace = read_trace(trace_path)
    page = render_html(trace, title=title or f"ACL trace: {Path(trace_path).name}")
    Path(out_path).write_text(page, encoding="utf-8")
    return len(trace.messages)
