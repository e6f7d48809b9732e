"""The ACL trace (the Sniffer): one JSON Lines record per message sent or dispatched.

The record format is `docs/trace-format.md`. Every process of a run appends to the same file,
named by `MAGARRO_TRACE`: the file is opened with `O_APPEND` and each record is one `write()`
of one line under 4 KiB (content cut to 1024 characters, then shorter, and the receivers list
cut, if the line would still be longer), so records of different processes never interleave.

API (stable):
- `trace_record(event, agent, msg, msg_id, t=None) -> dict`: the record (pure).
- `TraceRecorder(path)`: `.record(event, agent, msg, msg_id)`, `.run(run_id, platform)`,
  `.close()`; `TraceRecorder.from_env()` -> recorder for `$MAGARRO_TRACE`, or None.
- `read_trace(path) -> Iterator[dict]`: the records, skipping blank and broken lines.
- `MAX_RECORD_BYTES`, `MAX_CONTENT_CHARS`, `TRACE_ENV`.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from magarro.platform.acl import AclMessage

__all__ = ["MAX_CONTENT_CHARS", "MAX_RECORD_BYTES", "TRACE_ENV", "TraceRecorder", "read_trace",
           "trace_record"]

TRACE_ENV = "MAGARRO_TRACE"
MAX_CONTENT_CHARS = 1024
MAX_RECORD_BYTES = 4096 - 1  # the newline included, a record stays under 4 KiB


def _bare(jid: str) -> str:
    return jid.split("/", 1)[0]


def trace_record(event: str, agent: str, msg: AclMessage, msg_id: str,
                 t: float | None = None) -> dict:
    """The trace record of `msg`, as `agent` saw it (`event` is "send" or "recv")."""
    if event not in ("send", "recv"):
        raise ValueError(f"trace event must be 'send' or 'recv', not {event!r}")
    content = msg.content
    cut = content[:MAX_CONTENT_CHARS]
    return {
        "t": round(time.time() if t is None else t, 6),
        "event": event,
        "agent": _bare(agent),
        "msg_id": msg_id,
        "performative": str(msg.performative),
        "sender": _bare(msg.sender),
        "receivers": [_bare(r) for r in msg.receivers],
        "reply_to": [_bare(r) for r in msg.reply_to],
        "protocol": msg.protocol,
        "conversation_id": msg.conversation_id,
        "reply_with": msg.reply_with,
        "in_reply_to": msg.in_reply_to,
        "reply_by": None if msg.reply_by is None else
        msg.reply_by.strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
        "ontology": msg.ontology,
        "language": msg.language,
        "content": cut,
        "content_size": len(content.encode("utf-8", "surrogatepass")),
        "truncated": len(cut) < len(content),
    }


def _line(record: dict) -> bytes:
    return (json.dumps(record, ensure_ascii=False, separators=(",", ":")) + "\n").encode(
        "utf-8", "backslashreplace")


def encode_record(record: dict) -> bytes:
    """One line under 4 KiB: the content is cut further, then the receivers, until it fits."""
    line = _line(record)
    if len(line) <= MAX_RECORD_BYTES:
        return line
    record = dict(record)
    while len(line) > MAX_RECORD_BYTES and record["content"]:
        record["content"] = record["content"][: len(record["content"]) // 2]
        record["truncated"] = True
        line = _line(record)
    for key in ("receivers", "reply_to"):
        while len(line) > MAX_RECORD_BYTES and len(record[key]) > 1:
            record.setdefault(f"{key}_total", len(record[key]))
            record[key] = record[key][: len(record[key]) // 2]
            line = _line(record)
    if len(line) > MAX_RECORD_BYTES:  # absurdly long identifiers: keep the line parseable
        for key in ("conversation_id", "reply_with", "in_reply_to", "protocol", "ontology"):
            record[key] = record[key][:200]
        line = _line(record)
    return line


class TraceRecorder:
    """Appends trace records to one file, one `write()` per record (safe across processes)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._lock = threading.Lock()

    @classmethod
    def from_env(cls) -> TraceRecorder | None:
        path = os.environ.get(TRACE_ENV)
        return cls(path) if path else None

    def _write(self, line: bytes) -> None:
        with self._lock:
            if self._fd >= 0:
                os.write(self._fd, line)

    def record(self, event: str, agent: str, msg: AclMessage, msg_id: str,
               t: float | None = None) -> None:
        self._write(encode_record(trace_record(event, agent, msg, msg_id, t)))

    def run(self, run_id: str, platform: str, t: float | None = None) -> None:
        """The record naming the run (written once, by the launcher, when it opens the file)."""
        self._write(_line({"t": round(time.time() if t is None else t, 6), "event": "run",
                           "run_id": run_id, "platform": platform}))

    def close(self) -> None:
        with self._lock:
            if self._fd >= 0:
                os.close(self._fd)
                self._fd = -1

    def __enter__(self) -> TraceRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_trace(path: str | os.PathLike) -> Iterator[dict]:
    """The records of a trace file in file order; blank or unparseable lines are skipped."""
    with open(path, encoding="utf-8", errors="replace") as file:
        for line in file:
            line = line.strip()
            if not line:
                continue
            try:
                record = json.loads(line)
            except ValueError:
                continue
            if isinstance(record, dict) and "event" in record:
                yield record
