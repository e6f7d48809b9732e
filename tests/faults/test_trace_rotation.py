"""Issue 11, item 16: the trace of a long-running `serve` is rotated: it stays under
(KEEP + 1) x MAX bytes on disk, also with several processes appending to it, and every record
is whole (no line split or lost at a rotation)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from magarro.platform.acl import AclMessage, Performative
from magarro.platform.tracing import TraceRecorder, read_trace, rotated_paths


def _heartbeat(i: int) -> AclMessage:
    return AclMessage(performative=Performative.REQUEST, sender="render-1@localhost",
                      receivers=("ams@localhost",), content=json.dumps({"beat": i}),
                      ontology="fipa-agent-management", protocol="fipa-request",
                      conversation_id=f"c-{i}")


def _all_records(path):
    return [r for p in [path, *rotated_paths(path)] for r in read_trace(p)]


def test_trace__past_max_bytes__rotated_keeping_three(tmp_path):
    path = tmp_path / "trace.jsonl"
    with TraceRecorder(path, max_bytes=20_000, keep=3) as recorder:
        for i in range(2000):            # about 900 KB of heartbeats
            recorder.record("send", "render-1@localhost", _heartbeat(i), f"m-{i}")
    rotated = rotated_paths(path)
    assert [p.name for p in rotated] == ["trace.1.jsonl", "trace.2.jsonl", "trace.3.jsonl"]
    sizes = [p.stat().st_size for p in (path, *rotated)]
    assert all(size <= 20_000 + 4096 for size in sizes)
    beats = sorted(json.loads(r["content"])["beat"] for r in _all_records(path))
    assert beats == list(range(beats[0], 2000))   # the newest, none lost between the files


WRITER = textwrap.dedent("""
    import sys
    from magarro.platform.acl import AclMessage, Performative
    from magarro.platform.tracing import TraceRecorder
    path, name = sys.argv[1], sys.argv[2]
    recorder = TraceRecorder(path, max_bytes=30_000, keep=50)
    for i in range(1500):
        recorder.record("send", name, AclMessage(performative=Performative.INFORM,
                        sender=name, receivers=("x@localhost",), content=str(i)), f"{name}-{i}")
""")


def test_trace__two_processes_append_across_rotations__every_record_once(tmp_path):
    path = tmp_path / "trace.jsonl"
    writers = [subprocess.Popen([sys.executable, "-c", WRITER, str(path), f"p{n}@localhost"])
               for n in range(2)]
    assert [w.wait(60) for w in writers] == [0, 0]
    ids = [r["msg_id"] for r in _all_records(path)]
    assert len(ids) == len(set(ids)) == 3000       # none lost, none written twice
    assert len(rotated_paths(path)) >= 10          # it did rotate, many times
