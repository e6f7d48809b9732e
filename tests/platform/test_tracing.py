"""Trace records (docs/trace-format.md): fields, bounds, concurrent appends."""

import json
import multiprocessing
from datetime import datetime, timezone

from magarro.platform.acl import AclMessage, Performative
from magarro.platform.tracing import (
    MAX_RECORD_BYTES, TraceRecorder, encode_record, read_trace, trace_record,
)

FIELDS = {"t", "event", "agent", "msg_id", "performative", "sender", "receivers", "reply_to",
          "protocol", "conversation_id", "reply_with", "in_reply_to", "reply_by", "ontology",
          "language", "content", "content_size", "truncated"}

MSG = AclMessage(performative=Performative.CFP, sender="master@localhost/r1",
                 receivers=("a@localhost", "b@localhost/x"), content='{"@type":"x"}',
                 protocol="fipa-contract-net", conversation_id="c1", reply_with="w1",
                 reply_by=datetime(2025, 1, 1, tzinfo=timezone.utc), ontology="o")


def test_record__every_field_of_the_format_bare_jids():
    record = trace_record("send", "master@localhost/r1", MSG, "m1", t=1.5)
    assert set(record) == FIELDS
    assert record["agent"] == "master@localhost"
    assert record["receivers"] == ["a@localhost", "b@localhost"]
    assert record["reply_by"] == "2025-01-01T00:00:00.000000Z"
    assert record["truncated"] is False and record["content_size"] == 13


def test_record__long_content__cut_to_1024_chars():
    record = trace_record("recv", "a@localhost", MSG.replace(content="é" * 5000), "m")
    assert len(record["content"]) == 1024 and record["truncated"] is True
    assert record["content_size"] == 10000


def test_encode__worst_case_escapes_and_many_receivers__under_4k():
    msg = MSG.replace(content='"\\' * 3000,
                      receivers=tuple(f"render-{i}@localhost" for i in range(500)))
    line = encode_record(trace_record("send", "m@localhost", msg, "m"))
    assert len(line) <= MAX_RECORD_BYTES and line.endswith(b"\n")
    record = json.loads(line)
    assert record["truncated"] is True and record["receivers_total"] == 500


def _append_many(path: str, who: int) -> None:
    with TraceRecorder(path) as recorder:
        for i in range(200):
            recorder.record("send", f"p{who}@localhost", MSG.replace(content="x" * 1000), f"{i}")


def test_recorder__four_processes_append__no_line_interleaved(tmp_path):
    path = tmp_path / "trace.jsonl"
    TraceRecorder(path).run("run-1", "test")
    workers = [multiprocessing.get_context("fork").Process(target=_append_many,
                                                           args=(str(path), i))
               for i in range(4)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(30)
    lines = path.read_bytes().splitlines()
    assert len(lines) == 801
    assert all(json.loads(line) for line in lines)
    assert len(list(read_trace(path))) == 801


def test_read_trace__skips_blank_and_broken_lines(tmp_path):
    path = tmp_path / "t.jsonl"
    path.write_text('{"event":"run","t":1}\n\n{broken\n{"event":"send","t":2}\n[1]\n')
    assert [r["t"] for r in read_trace(path)] == [1, 2]


def test_from_env(tmp_path, monkeypatch):
    monkeypatch.delenv("MAGARRO_TRACE", raising=False)
    assert TraceRecorder.from_env() is None
    monkeypatch.setenv("MAGARRO_TRACE", str(tmp_path / "x.jsonl"))
    recorder = TraceRecorder.from_env()
    recorder.record("recv", "a@localhost", MSG, "m")
    recorder.close()
    assert next(read_trace(tmp_path / "x.jsonl"))["event"] == "recv"
