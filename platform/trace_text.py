"""A trace as text in a terminal: a sequence diagram with one column per agent, or a list.

The diagram draws each message as one line, `|---request-->|` between the sender's and the
receivers' lifelines, followed by its protocol, conversation and any violation the checker found;
when the agents do not fit the terminal's width, the list form gives the same facts per line.
"""

from __future__ import annotations

from collections.abc import Sequence

from magarro.platform.trace_check import Violation
from magarro.platform.trace_messages import TraceMessage

GUTTER = 10  # "+12.345s " and a space


def short(jid: str) -> str:
    return jid.split("@", 1)[0]


def agents_of(messages: Sequence[TraceMessage]) -> list[str]:
    seen: dict[str, None] = {}
    for message in messages:
        seen.setdefault(message.sender, None)
        for receiver in message.receivers:
            seen.setdefault(receiver, None)
    return list(seen)


def _suffix(message: TraceMessage, marks: dict[str, list[Violation]]) -> str:
    text = f"  {message.protocol or '-'} conv={message.conversation_id or '-'}"
    found = marks.get(message.msg_id, [])
    if found:
        text += "  !! " + ", ".join(sorted({str(v.kind) for v in found}))
    return text


def _time(message: TraceMessage, t0: float) -> str:
    return f"+{message.t - t0:.3f}s".ljust(GUTTER)


def list_lines(messages: Sequence[TraceMessage], marks: dict[str, list[Violation]]) -> list[str]:
    if not messages:
        return []
    t0 = messages[0].t
    return [f"{_time(m, t0)}{short(m.sender)} -> {','.join(short(r) for r in m.receivers)}  "
            f"{m.performative}{_suffix(m, marks)}" for m in messages]


def diagram_width(messages: Sequence[TraceMessage]) -> tuple[list[str], int, int]:
    """The agents, the column width and the diagram's width (without suffixes)."""
    agents = agents_of(messages)
    column = max([12] + [len(short(a)) + 2 for a in agents]
                 + [len(m.performative) + 6 for m in messages])
    return agents, column, GUTTER + column * max(1, len(agents))


def diagram_lines(messages: Sequence[TraceMessage],
                  marks: dict[str, list[Violation]]) -> list[str]:
    if not messages:
        return []
    agents, column, width = diagram_width(messages)
    centre = {agent: GUTTER + column * i + column // 2 for i, agent in enumerate(agents)}
    head = [" "] * width
    for agent, x in centre.items():
        name = short(agent)
        start = max(0, x - len(name) // 2)
        head[start:start + len(name)] = name
    lines = ["".join(head).rstrip()]
    t0 = messages[0].t
    for message in messages:
        row = [" "] * width
        for x in centre.values():
            row[x] = "|"
        sx = centre[message.sender]
        targets = [centre[r] for r in message.receivers] or [sx]
        lo, hi = min(targets + [sx]), max(targets + [sx])
        if lo == hi:  # to itself
            row[sx + 1:sx + 4] = "-->"
            label_at = sx + 5
            row[label_at:label_at + len(message.performative)] = message.performative
        else:
            for x in range(lo + 1, hi):
                if row[x] == " ":
                    row[x] = "-"
            for x in targets:
                if x > sx:
                    row[x - 1] = ">"
                elif x < sx:
                    row[x + 1] = "<"
            label = message.performative
            near = min((x for x in targets if x != sx), key=lambda x: abs(x - sx))
            a, b = min(sx, near), max(sx, near)
            start = a + 2 + max(0, (b - a - 3 - len(label)) // 2)
            row[start:start + len(label)] = label
        row[:GUTTER] = _time(message, t0)
        lines.append("".join(row).rstrip() + _suffix(message, marks))
    return lines


def render_text(messages: Sequence[TraceMessage], marks: dict[str, list[Violation]], *,
                form: str = "auto", width: int = 120) -> list[str]:
    """The lines to print: `form` is "diagram", "list" or "auto" (diagram when it fits)."""
    if form == "auto":
        _, _, needed = diagram_width(messages)
        form = "diagram" if needed + 30 <= width else "list"
    return diagram_lines(messages, marks) if form == "diagram" else list_lines(messages, marks)
