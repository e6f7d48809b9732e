"""Reading a trace: send and recv records joined into one message each."""

from __future__ import annotations

import json

import pytest
import tracegen

from magarro.platform.trace_messages import TraceError, read_trace, trace_from_lines


def record(**fields) -> str:
    base = {"t": 10.0, "event": "send", "agent": "a@x", "msg_id": "m1", "performative": "inform",
            "sender": "a@x", "receivers": ["b@x"], "protocol": "", "conversation_id": ""}
    return json.dumps(base | fields)


def test_read__cfp_to_three__one_message_with_three_receipts(tmp_path):
    path = tracegen.platform_run(tmp_path / "run.jsonl")
    trace = read_trace(path)
    cfp = next(m for m in trace.messages if m.performative == "cfp")
    assert len(cfp.receivers) == 3
    assert sorted(agent for agent, _ in cfp.received) == sorted(cfp.receivers)
    assert cfp.sent_at == cfp.t
    sends = sum(1 for line in path.read_text().splitlines() if '"event":"send"' in line)
    assert len(trace.messages) == sends


def test_read__recv_before_send_in_file__send_time_and_fields_win():
    lines = [record(event="recv", agent="b@x", t=10.002), record(t=10.0, content="from sender")]
    (message,) = trace_from_lines(lines).messages
    assert message.t == 10.0 and message.sent_at == 10.0
    assert message.received == (("b@x", 10.002),)
    assert message.content == "from sender"


def test_read__recv_without_send__message_timed_by_receipt():
    (message,) = trace_from_lines([record(event="recv", agent="b@x", t=12.5)]).messages
    assert message.sent_at is None and message.t == 12.5


def test_read__same_record_twice__counted_once():
    trace = trace_from_lines([record(), record(), record(event="recv", agent="b@x"),
                              record(event="recv", agent="b@x")])
    assert len(trace.messages) == 1 and len(trace.messages[0].received) == 1


def test_read__records_out_of_time_order__messages_sorted_and_indexed():
    trace = trace_from_lines([record(msg_id="late", t=20.0), record(msg_id="early", t=5.0)])
    assert [(m.msg_id, m.index) for m in trace.messages] == [("early", 0), ("late", 1)]


def test_read__unknown_fields_and_run_record__skipped():
    lines = [json.dumps({"t": 1, "event": "run", "run_id": "r", "platform": "p"}),
             record(extra={"nested": True}, receivers_total=9), ""]
    trace = trace_from_lines(lines)
    assert len(trace.messages) == 1 and trace.problems == () and trace.run["run_id"] == "r"


def test_read__full_jids__made_bare():
    (message,) = trace_from_lines([record(sender="a@x/res", receivers=["b@x/r2"])]).messages
    assert (message.sender, message.receivers) == ("a@x", ("b@x",))


@pytest.mark.parametrize("line, reason", [
    ("not json", "not JSON"),
    ("[1]", "not a JSON object"),
    (json.dumps({"event": "poke", "t": 1}), "unknown event"),
    (record(t="yesterday"), "t is not"),
    (record(t=float("nan")), "t is not"),
    (record(performative=""), "performative is missing"),
    (record(receivers="b@x,c@x"), None),  # a single string is taken as one receiver
    (record(receivers=[1, 2]), "receivers is not"),
])
def test_read__bad_line__problem_with_reason_never_a_crash(line, reason):
    trace = trace_from_lines([line])
    if reason is None:
        assert trace.problems == () and len(trace.messages) == 1
    else:
        assert len(trace.problems) == 1 and reason in trace.problems[0].reason
        assert trace.problems[0].line == 1


def test_read__missing_file_or_directory__trace_error(tmp_path):
    with pytest.raises(TraceError, match="no trace file"):
        read_trace(tmp_path / "absent.jsonl")
    with pytest.raises(TraceError, match="is a directory"):
        read_trace(tmp_path)


def test_read__reply_by_iso__unix_seconds():
    (m,) = trace_from_lines([record(reply_by="2025-01-01T00:00:01.500000Z")]).messages
    assert m.reply_by_time == 1735689601.5
    (m,) = trace_from_lines([record(reply_by="soon")]).messages
    assert m.reply_by_time is None
