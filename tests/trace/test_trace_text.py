"""`magarro trace show`: the sequence as text."""

from __future__ import annotations

import tracegen

from magarro.agents.cli import main
from magarro.platform.trace_check import check_trace
from magarro.platform.trace_messages import read_trace
from magarro.platform.trace_text import diagram_lines, list_lines


def test_show__diagram__one_line_per_message_with_arrow_towards_receiver(tmp_path):
    trace = read_trace(tracegen.platform_run(tmp_path / "run.jsonl"))
    lines = diagram_lines(trace.messages, {})
    assert len(lines) == 1 + len(trace.messages)
    header, first = lines[0], lines[1]
    # the first message is df's request to the AMS, drawn rightwards: df's lifeline is first
    assert header.index("df") < header.index("ams")
    assert "request" in first and ">|" in first and "|<" not in first
    cfp = next(line for line in lines if "cfp" in line)
    assert cfp.count(">") == 3  # one head per receiver


def test_show__conversation_option__only_that_conversation(tmp_path, capsys):
    path = tracegen.platform_run(tmp_path / "run.jsonl")
    trace = read_trace(path)
    conv = next(m.conversation_id for m in trace.messages if m.protocol == "fipa-contract-net")
    assert main(["trace", "show", str(path), "--conversation", conv, "--format", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    expected = [m for m in trace.messages if m.conversation_id == conv]
    assert len(out) == len(expected)
    assert all(f"conv={conv}" in line for line in out)
    assert out[0].split()[1:5] == ["master", "->", "render-1,render-2,render-3", "cfp"]


def test_show__violation__marked_on_its_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    offending = tracegen.broken_trace(path, "wrong-in-reply-to")
    trace = read_trace(path)
    marks = {}
    for v in check_trace(trace).violations:
        marks.setdefault(v.msg_id, []).append(v)
    lines = list_lines(trace.messages, marks)
    flagged = [i for i, line in enumerate(lines) if "!! wrong-in-reply-to" in line]
    assert flagged == [next(m.index for m in trace.messages if m.msg_id == offending)]


def test_show__unknown_conversation__exit_1(tmp_path, capsys):
    path = tracegen.platform_run(tmp_path / "run.jsonl")
    assert main(["trace", "show", str(path), "--conversation", "nope"]) == 1
    assert "no message matches" in capsys.readouterr().err
