"""The live viewer's server without a browser: following the file, the event stream."""

from __future__ import annotations

import asyncio
import json

import aiohttp
import tracegen

from magarro.platform.trace_live import TraceFollower, serve_live


def test_follower__line_being_written__waits_for_its_newline(tmp_path):
    path = tmp_path / "t.jsonl"
    record = json.dumps({"t": 1, "event": "send", "agent": "a@x", "msg_id": "1",
                         "performative": "inform", "sender": "a@x", "receivers": ["b@x"]})
    follower = TraceFollower(path)
    assert follower.poll() == (False, [])  # no file yet
    path.write_text(record[:20])
    assert follower.poll() == (False, [])
    with path.open("a") as stream:
        stream.write(record[20:] + "\n")
    reset, changed = follower.poll()
    assert not reset and [m.msg_id for m in changed] == ["1"]
    assert follower.problems == []


def test_follower__file_truncated__starts_again(tmp_path):
    path = tracegen.platform_run(tmp_path / "t.jsonl")
    follower = TraceFollower(path)
    _, first = follower.poll()
    assert len(first) > 50
    path.write_text("")
    tracegen.request(tracegen.TraceScript(path), "a", "b", {"x": 1})
    reset, changed = follower.poll()
    assert reset and len(follower.joiner) == 3


async def test_live_server__events__snapshot_then_appended_messages(tmp_path):
    path = tmp_path / "t.jsonl"
    script = tracegen.TraceScript(path)
    tracegen.request(script, "render-1", "ams", {"register": {}})
    server = await serve_live(path, poll_interval=0.02)
    try:
        async with aiohttp.ClientSession() as client:
            async with client.get(server.url) as page:
                assert page.status == 200 and '"live":"events"' in await page.text()
            async with client.get(server.url + "events") as stream:
                assert stream.headers["Content-Type"] == "text/event-stream"
                seen: list[str] = []

                async def read_until(count: int) -> None:
                    event = ""
                    async for raw in stream.content:
                        line = raw.decode().rstrip("\n")
                        if line.startswith("event: "):
                            event = line[7:]
                        elif line.startswith("data: ") and event == "messages":
                            seen.extend(m["msg_id"] for m in json.loads(line[6:]))
                            if len(set(seen)) >= count:
                                return

                await asyncio.wait_for(read_until(3), 5)
                tracegen.request(script, "render-2", "ams", {"register": {}})
                await asyncio.wait_for(read_until(6), 5)
        assert len(set(seen)) == 6
    finally:
        script.close()
        await server.close()
