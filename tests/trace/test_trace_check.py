"""The conversation checker on traces written by the platform's own recorder."""

from __future__ import annotations

import json

import pytest
import tracegen
from hypothesis import given, settings
from hypothesis import strategies as st

from magarro.agents.cli import main
from magarro.platform.trace_check import ViolationKind, check_trace
from magarro.platform.trace_messages import read_trace, trace_from_lines
from magarro.platform.trace_text import render_text


def kinds(report) -> set[str]:
    return {str(v.kind) for v in report.violations}


def test_check__realistic_platform_run__no_violation(tmp_path):
    # AMS and DF registration, DF search, three contract-net rounds (one failure), a query
    trace = read_trace(tracegen.platform_run(tmp_path / "run.jsonl"))
    report = check_trace(trace)
    assert report.violations == ()
    assert report.checked_messages == len(trace.messages) > 50
    assert report.conversations == len({m.conversation_id for m in trace.messages})


@pytest.mark.parametrize("name", sorted(tracegen.BROKEN))
def test_check__trace_breaking_one_rule__caught_on_the_offending_message(tmp_path, name):
    path = tmp_path / f"{name}.jsonl"
    offending = tracegen.broken_trace(path, name)
    report = check_trace(read_trace(path))
    assert kinds(report) == {tracegen.EXPECTED_KIND[name]}, report.violations
    assert report.violations[0].msg_id == offending


@pytest.mark.parametrize("name", sorted(tracegen.BROKEN))
def test_trace_check_command__broken_trace__exit_1_naming_the_message(tmp_path, capsys, name):
    path = tmp_path / f"{name}.jsonl"
    offending = tracegen.broken_trace(path, name)
    assert main(["trace", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert f"message {offending} " in out
    assert tracegen.EXPECTED_KIND[name] in out


def test_trace_check_command__clean_trace__exit_0(tmp_path, capsys):
    path = tracegen.platform_run(tmp_path / "run.jsonl")
    assert main(["trace", "check", str(path)]) == 0
    assert "0 violations" in capsys.readouterr().out


def test_trace_check_command__missing_file__exit_2_with_reason(tmp_path, capsys):
    assert main(["trace", "check", str(tmp_path / "nope.jsonl")]) == 2
    assert "no trace file" in capsys.readouterr().err


def test_check__line_not_a_record__bad_record_with_its_line(tmp_path):
    path = tracegen.platform_run(tmp_path / "run.jsonl")
    with path.open("a") as stream:
        stream.write('{"t": 1, "event": "send", "performative": "inform"\n')  # cut short
        stream.write('[1, 2]\n')
    lines = len(path.read_text().splitlines())
    report = check_trace(read_trace(path))
    assert [(str(v.kind), v.line) for v in report.violations] == [
        ("bad-record", lines - 1), ("bad-record", lines)]


def test_check__allow_open__never_closed_left_out(tmp_path):
    path = tmp_path / "open.jsonl"
    tracegen.broken_trace(path, "never-closed")
    assert check_trace(read_trace(path), include_open=False).violations == ()


def test_check__late_propose__one_violation_and_dialogue_goes_on(tmp_path):
    # cfp(reply-by 2 s) -> 3 s later propose -> accept -> inform: late, nothing else
    with tracegen.TraceScript(tmp_path / "t.jsonl") as script:
        cfp = script.send("cfp", "master", ["render-1"], protocol="fipa-contract-net",
                          conversation_id="c1", reply_with="cfp-1", reply_by=script.deadline(2))
        script.wait(3)
        script.reply(cfp, "propose", "render-1", reply_with="p-1")
        script.send("accept-proposal", "master", ["render-1"], protocol="fipa-contract-net",
                    conversation_id="c1", in_reply_to="p-1", reply_with="a-1")
        script.send("inform", "render-1", ["master"], protocol="fipa-contract-net",
                    conversation_id="c1", in_reply_to="a-1")
    report = check_trace(read_trace(tmp_path / "t.jsonl"))
    assert [str(v.kind) for v in report.violations] == ["late-reply"]
    assert "after the reply-by" in report.violations[0].detail


def test_check__inform_after_agree_past_reply_by__not_late(tmp_path):
    # request(reply-by 1 s) -> agree at once -> inform 5 s later: reply-by bounds the first answer
    with tracegen.TraceScript(tmp_path / "t.jsonl") as script:
        ask = script.send("request", "master", ["df"], protocol="fipa-request",
                          conversation_id="r1", reply_with="rw-1", reply_by=script.deadline(1))
        script.reply(ask, "agree", "df")
        script.wait(5)
        script.reply(ask, "inform", "df")
    assert check_trace(read_trace(tmp_path / "t.jsonl")).violations == ()


def test_check__iterated_contract_net__second_round_accepted(tmp_path):
    # cfp -> propose -> cfp (new round) -> propose -> accept -> inform
    with tracegen.TraceScript(tmp_path / "t.jsonl") as script:
        p = "fipa-iterated-contract-net"
        cfp = script.send("cfp", "master", ["render-1", "render-2"], protocol=p,
                          conversation_id="i1", reply_with="c1")
        a = script.reply(cfp, "propose", "render-1", reply_with="p1")
        b = script.reply(cfp, "propose", "render-2", reply_with="p2")
        script.send("reject-proposal", "master", ["render-2"], protocol=p,
                    conversation_id="i1", in_reply_to=b.reply_with)
        cfp2 = script.send("cfp", "master", ["render-1"], protocol=p, conversation_id="i1",
                           in_reply_to=a.reply_with, reply_with="c2")
        script.reply(cfp2, "propose", "render-1", reply_with="p3")
        script.send("accept-proposal", "master", ["render-1"], protocol=p,
                    conversation_id="i1", in_reply_to="p3", reply_with="acc")
        script.send("inform", "render-1", ["master"], protocol=p, conversation_id="i1",
                    in_reply_to="acc")
    assert check_trace(read_trace(tmp_path / "t.jsonl")).violations == ()


def test_check__subscription_left_open__never_closed_on_last_inform(tmp_path):
    # subscribe -> agree -> inform, no cancel
    with tracegen.TraceScript(tmp_path / "t.jsonl") as script:
        sub = script.send("subscribe", "master", ["df"], protocol="fipa-subscribe",
                          conversation_id="s1", reply_with="s")
        script.reply(sub, "agree", "df")
        script.reply(sub, "inform", "df")
    trace = read_trace(tmp_path / "t.jsonl")
    report = check_trace(trace)
    assert [(str(v.kind), v.msg_id) for v in report.violations] == [
        ("never-closed", trace.messages[-1].msg_id)]
    assert "SUBSCRIBED" in report.violations[0].detail


def test_check__messages_outside_any_protocol__not_checked():
    lines = ['{"t":1,"event":"send","agent":"a@x","msg_id":"1","performative":"inform",'
             '"sender":"a@x","receivers":["b@x"]}']
    report = check_trace(trace_from_lines(lines))
    assert report.ok and report.unchecked_messages == 1 and report.checked_messages == 0


def test_violation_kind__every_kind_has_a_breaking_trace():
    assert set(tracegen.EXPECTED_KIND.values()) | {"bad-record"} == {str(k) for k in ViolationKind}


def test_trace_commands__registration__imports_nothing_heavy():
    import subprocess
    import sys

    code = ("import sys, argparse; import magarro.platform.trace_commands as c; "
            "c.register(argparse.ArgumentParser().add_subparsers()); "
            "heavy = {'aiohttp', 'spade', 'mitsuba', 'magarro.platform.trace_check'} "
            "& set(sys.modules); assert not heavy, heavy")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


_PERFORMATIVES = ["request", "agree", "refuse", "inform", "failure", "cfp", "propose",
                  "accept-proposal", "reject-proposal", "cancel", "not-understood",
                  "subscribe", "query-ref", "confirm"]
_record = st.fixed_dictionaries({
    "t": st.floats(0, 100), "event": st.sampled_from(["send", "recv"]),
    "agent": st.sampled_from(["a@x", "b@x", "c@x"]),
    "msg_id": st.sampled_from(["", "1", "2", "3", "4", "5", "6"]),
    "performative": st.sampled_from(_PERFORMATIVES),
    "sender": st.sampled_from(["a@x", "b@x", "c@x"]),
    "receivers": st.lists(st.sampled_from(["a@x", "b@x", "c@x"]), max_size=3),
    "protocol": st.sampled_from(["", "fipa-request", "fipa-contract-net", "fipa-subscribe",
                                 "fipa-iterated-contract-net", "no-such"]),
    "conversation_id": st.sampled_from(["", "c1", "c2"]),
    "reply_with": st.sampled_from(["", "r1", "r2"]),
    "in_reply_to": st.sampled_from(["", "r1", "r2", "zz"]),
    "reply_by": st.sampled_from([None, "1970-01-01T00:00:50Z", "bad"]),
})


@settings(max_examples=100, deadline=None)
@given(st.lists(st.one_of(_record.map(json.dumps), st.text(max_size=20)), max_size=25))
def test_check__any_lines__violations_name_a_message_or_a_line_never_crash(lines):
    trace = trace_from_lines(lines)
    report = check_trace(trace)
    ids = {m.msg_id for m in trace.messages}
    for violation in report.violations:
        assert violation.msg_id in ids or (violation.kind == ViolationKind.BAD_RECORD
                                           and 1 <= violation.line <= len(lines))
    render_text(trace.messages, {}, form="diagram")
    render_text(trace.messages, {}, form="list")
