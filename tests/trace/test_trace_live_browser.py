"""The live viewer in real headless Chromium while messages are appended to the trace."""

from __future__ import annotations

import shutil

import pytest
import pytest_asyncio
import tracegen
from chromium import Chromium
from test_trace_viewer_browser import FRAME, SCAN, change

from magarro.platform.trace_live import serve_live
from magarro.platform.trace_messages import read_trace

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(60),
    pytest.mark.skipif(shutil.which("chromium") is None,
                       reason="chromium is not installed (make test installs Debian's chromium)"),
]


@pytest_asyncio.fixture(loop_scope="session")
async def live_browser():
    chromium = await Chromium(width=1400, height=900).start()
    try:
        yield chromium
    finally:
        await chromium.close()


async def test_live__messages_appended__arrows_appear_filter_and_click_work(live_browser,
                                                                             tmp_path):
    browser = live_browser
    path = tmp_path / "live.jsonl"
    with tracegen.TraceScript(path) as script:
        tracegen.request(script, "render-1", "ams", {"register": {"name": "render-1"}})
        resume = script.now
    server = await serve_live(path, poll_interval=0.05)
    try:
        assert server.url.startswith("http://127.0.0.1:")
        await browser.navigate(server.url)
        await browser.wait_for("window.traceViewer && traceViewer.messageCount() === 3")

        # the platform goes on: a contract-net round, then a reply that names nothing sent
        with tracegen.TraceScript(path, t0=resume + 1) as script:
            tracegen.contract_net_round(script, task="t-1", bidders=["render-1", "render-2"],
                                        winner="render-2")
            ask = script.send("request", "master", ["df"], protocol="fipa-request",
                              conversation_id="late-conv", reply_with="rw-x")
            script.reply(ask, "inform", "df", in_reply_to="rw-nobody")
        trace = read_trace(path)
        total = len(trace.messages)
        await browser.wait_for(f"traceViewer.messageCount() === {total}")
        await browser.wait_for("traceViewer.violationCount() === 1")
        await browser.evaluate(FRAME)
        scan = await browser.evaluate(SCAN)
        assert scan["seen"] == sorted(m.msg_id for m in trace.messages)
        assert scan["duplicated"] == 0

        bad = trace.messages[-1]
        assert await browser.evaluate(
            "[...document.querySelectorAll('#canvas .arrow.violation')]"
            ".map((g) => g.dataset.msg)") == [bad.msg_id]

        await browser.evaluate(change("f-protocol", "fipa-contract-net"))
        cnet = sorted(m.msg_id for m in trace.messages if m.protocol == "fipa-contract-net")
        assert (await browser.evaluate(SCAN))["seen"] == cnet

        # one more message while filtered: it arrives, and the filter still hides it
        with tracegen.TraceScript(path, t0=trace.messages[-1].t + 1) as script:
            tracegen.request(script, "render-2", "df", {"deregister": {"name": "render-2"}})
        await browser.wait_for(f"traceViewer.messageCount() === {total + 3}")
        await browser.evaluate(FRAME)
        assert (await browser.evaluate(SCAN))["seen"] == cnet

        await browser.evaluate(change("f-protocol", ""))
        newest = read_trace(path).messages[-1]
        await browser.evaluate(
            "(() => { const s = document.getElementById('scroller');"
            " s.scrollTop = s.scrollHeight; return true; })()")
        await browser.evaluate(FRAME)
        box = await browser.evaluate(
            f"(() => {{ const r = document.querySelector('.arrow[data-msg=\"{newest.msg_id}\"] "
            f"text.label').getBoundingClientRect(); return [r.left + r.width / 2, "
            f"r.top + r.height / 2]; }})()")
        await browser.click(*box)
        await browser.evaluate(FRAME)
        detail = await browser.evaluate("document.getElementById('detail').innerText")
        assert newest.conversation_id in detail and "deregister" in detail
        assert browser.console_errors() == []
    finally:
        await server.close()
