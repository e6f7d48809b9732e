"""The ACL trace (the Sniffer): one JSON Lines record per message sent or dispatched.

The record format is `docs/trace-format.md`. Every process of a run appends to the same file,
named by `MAGARRO_TRACE`: the file is opened with `O_APPEND` and each record is one `write()`
of one line under 4 KiB (content cut to 1024 characters, then shorter, and the receivers list
cut, if the line would still be longer), so records of different processes never interleave.

Rotation (an idle `magarro serve` traced its heartbeats, about 170 KB a minute, for ever): once
the file passes `MAGARRO_TRACE_MAX_BYTES` (default 64 MiB), the process that wrote past it
renames it to `NAME.1.jsonl` (`.1` to `.2`, ... the oldest beyond `MAGARRO_TRACE_KEEP`, default
3, removed) under an `flock` on `NAME.lock`, so that two processes never rotate the same file
twice; every recorder notices that its file was renamed (another inode at the path) and reopens
the path before its next record. The trace on disk stays under (KEEP + 1) x MAX bytes.

API (stable):
- `trace_record(event, agent, msg, msg_id, t=None) -> dict`: the record (pure).
- `TraceRecorder(path)`: `.record(event, agent, msg, msg_id)`, `.run(run_id, platform)`,
  `.close()`; `TraceRecorder.from_env()` -> recorder for `$MAGARRO_TRACE`, or None.
- `read_trace(path) -> Iterator[dict]`: the records, skipping blank and broken lines.
- `rotated_paths(path) -> list[Path]`: the rotated files, newest first.
- `MAX_RECORD_BYTES`, `MAX_CONTENT_CHARS`, `TRACE_ENV`, `MAX_BYTES_ENV`, `KEEP_ENV`.
"""

from __future__ import annotations

import fcntl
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
MAX_BYTES_ENV = "MAGARRO_TRACE_MAX_BYTES"
KEEP_ENV = "MAGARRO_TRACE_KEEP"
DEFAULT_MAX_BYTES = 64 * 2**20
DEFAULT_KEEP = 3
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
    """Appends trace records to one file, one `write()` per record (safe across processes),
    rotated past `max_bytes` (None: `$MAGARRO_TRACE_MAX_BYTES` or 64 MiB) keeping `keep`."""

    def __init__(self, path: str | os.PathLike, *, max_bytes: int | None = None,
                 keep: int | None = None) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes if max_bytes is not None else \
            int(os.environ.get(MAX_BYTES_ENV) or DEFAULT_MAX_BYTES)
        self.keep = keep if keep is not None else int(os.environ.get(KEEP_ENV) or DEFAULT_KEEP)
        self._lock = threading.Lock()
        self._fd = -1
        self._open()

    def _open(self) -> None:
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._inode = os.fstat(self._fd).st_ino

    @classmethod
    def from_env(cls) -> TraceRecorder | None:
        path = os.environ.get(TRACE_ENV)
        return cls(path) if path else None

    def _write(self, line: bytes) -> None:
        with self._lock:
            if self._fd < 0:
                return
            self._follow()
            os.write(self._fd, line)
            if self.max_bytes > 0 and os.fstat(self._fd).st_size > self.max_bytes:
                self._rotate()

    def _follow(self) -> None:
        """Reopens the path when another process rotated the file away from under us."""
        try:
            moved = os.stat(self.path).st_ino != self._inode
        except FileNotFoundError:
            moved = True
        if moved:
            os.close(self._fd)
            self._open()

    def _rotate(self) -> None:
        lock = os.open(self.path.with_name(self.path.name + ".lock"), os.O_RDWR | os.O_CREAT,
                       0o644)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:  # another process may have rotated it while we waited for the lock
                current = os.stat(self.path)
            except FileNotFoundError:
                return
            if current.st_ino != self._inode or current.st_size <= self.max_bytes:
                return
            paths = rotated_paths(self.path, self.keep + 1)
            for index in range(len(paths) - 1, -1, -1):
                if index + 1 >= self.keep:
                    paths[index].unlink(missing_ok=True)
                elif paths[index].exists():
                    os.replace(paths[index], paths[index + 1])
            if self.keep > 0:
                os.replace(self.path, paths[0])
            else:
                self.path.unlink(missing_ok=True)
        finally:
            os.close(lock)
        os.close(self._fd)
        self._open()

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


def rotated_paths(path: str | os.PathLike, count: int | None = None) -> list[Path]:
    """`NAME.1.jsonl`, `NAME.2.jsonl`, ... for trace `NAME.jsonl` (newest first): the first
    `count`, or those that exist."""
    path = Path(path)
    numbered = [path.with_name(f"{path.stem}.{i}{path.suffix}") for i in range(1, 1 + (
        count if count is not None else 1000))]
    return numbered if count is not None else [p for p in numbered if p.exists()]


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
