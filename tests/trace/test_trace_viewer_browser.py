"""The viewer page in real headless Chromium (Debian's `chromium`): arrows, filters, clicks."""

from __future__ import annotations

import shutil
import time

import pytest
import pytest_asyncio
import tracegen
from chromium import Chromium

from magarro.platform.trace_messages import read_trace
from magarro.platform.trace_view import render_html, write_view

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(60),
    pytest.mark.skipif(shutil.which("chromium") is None,
                       reason="chromium is not installed (make test installs Debian's chromium)"),
]

# Every arrow drawn while scrolling the diagram from top to bottom, and whether any view drew
# one message twice. Only the rows in view exist in the page, so this is how all are counted.
SCAN = """(async () => {
  const sc = document.getElementById('scroller'), seen = new Set(), frame = () =>
    new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  let duplicated = 0, most = 0;
  for (let top = 0; ; top += sc.clientHeight) {
    sc.scrollTop = top; await frame();
    const ids = [...document.querySelectorAll('#canvas .arrow')].map((g) => g.dataset.msg);
    if (new Set(ids).size !== ids.length) duplicated++;
    most = Math.max(most, ids.length);
    ids.forEach((i) => seen.add(i));
    if (top + sc.clientHeight >= sc.scrollHeight) break;
  }
  sc.scrollTop = 0; await frame();
  return {seen: [...seen].sort(), duplicated, most};
})()"""

FRAME = "new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"


def change(control: str, value) -> str:
    """What a user's edit does: set the control, fire its event, wait for the redraw."""
    if isinstance(value, bool):
        setter = f"el.checked = {str(value).lower()}; el.dispatchEvent(new Event('change'));"
    else:
        event = "change" if control.startswith("f-agent") or control.startswith("f-protocol") \
            else "input"
        setter = f"el.value = {value!r}; el.dispatchEvent(new Event('{event}'));"
    return f"(async () => {{ const el = document.getElementById('{control}'); {setter} " \
           f"await {FRAME}; return true; }})()"


@pytest_asyncio.fixture(scope="module", loop_scope="session")
async def browser():
    chromium = await Chromium(width=1400, height=900).start()
    try:
        yield chromium
    finally:
        await chromium.close()


@pytest.fixture(scope="module")
def run_page(tmp_path_factory):
    folder = tmp_path_factory.mktemp("view")
    trace_path = tracegen.platform_run(folder / "run.jsonl")
    write_view(trace_path, folder / "run.html")
    return folder / "run.html", read_trace(trace_path)


async def open_page(browser: Chromium, url: str) -> None:
    await browser.navigate(url)
    await browser.wait_for("window.traceViewer && window.traceViewer.ready")
    await browser.evaluate(FRAME)


async def test_viewer__platform_run__one_arrow_per_message(browser, run_page):
    page, trace = run_page
    await open_page(browser, page.as_uri())
    ids = sorted(m.msg_id for m in trace.messages)
    assert await browser.evaluate("traceViewer.messageCount()") == len(ids)
    grouped = await browser.evaluate(SCAN)
    assert grouped["seen"] == ids and grouped["duplicated"] == 0
    assert await browser.evaluate(change("f-group", False))
    chronological = await browser.evaluate(SCAN)
    assert chronological["seen"] == ids and chronological["duplicated"] == 0
    # lifelines: one column head per agent
    agents = {m.sender for m in trace.messages} | {r for m in trace.messages for r in m.receivers}
    assert await browser.evaluate("document.querySelectorAll('.head').length") == len(agents)
    assert browser.console_errors() == []


async def test_viewer__filters_and_folding__hide_what_they_should(browser, run_page):
    page, trace = run_page
    await open_page(browser, page.as_uri())
    by_protocol = sorted(m.msg_id for m in trace.messages if m.protocol == "fipa-contract-net")
    await browser.evaluate(change("f-protocol", "fipa-contract-net"))
    assert (await browser.evaluate(SCAN))["seen"] == by_protocol

    await browser.evaluate(change("f-agent", tracegen.jid("render-3")))
    both = sorted(m.msg_id for m in trace.messages if m.protocol == "fipa-contract-net"
                  and tracegen.jid("render-3") in (m.sender, *m.receivers))
    assert (await browser.evaluate(SCAN))["seen"] == both
    assert 0 < len(both) < len(by_protocol)

    await browser.evaluate(change("f-agent", ""))
    await browser.evaluate(change("f-protocol", ""))
    t0 = trace.messages[0].t
    await browser.evaluate(change("f-from", "1"))
    await browser.evaluate(change("f-to", "3"))
    window = sorted(m.msg_id for m in trace.messages if 1 <= m.t - t0 <= 3)
    assert (await browser.evaluate(SCAN))["seen"] == window
    await browser.evaluate(change("f-from", ""))
    await browser.evaluate(change("f-to", ""))

    conv = next(m.conversation_id for m in trace.messages if m.protocol == "fipa-query")
    await browser.evaluate(change("f-conv", conv))
    in_conv = sorted(m.msg_id for m in trace.messages if m.conversation_id == conv)
    assert (await browser.evaluate(SCAN))["seen"] == in_conv
    # folding: a real click on the conversation's header hides its arrows, a second shows them
    box = await browser.evaluate(
        "(() => { const r = document.querySelector('.conv-header rect').getBoundingClientRect();"
        " return [r.left + 40, r.top + r.height / 2]; })()")
    await browser.click(*box)
    await browser.evaluate(FRAME)
    assert await browser.evaluate("document.querySelectorAll('#canvas .arrow').length") == 0
    assert "\u25b8" in await browser.evaluate("document.querySelector('.conv-header').textContent")
    await browser.click(*box)
    await browser.evaluate(FRAME)
    assert (await browser.evaluate(SCAN))["seen"] == in_conv


async def test_viewer__click_on_arrow__whole_message_shown(browser, run_page):
    page, trace = run_page
    await open_page(browser, page.as_uri())
    target = next(m for m in trace.messages if m.performative == "propose")
    await browser.evaluate(f"traceViewer.select({target.msg_id!r})")  # scrolls it into view
    await browser.evaluate(FRAME)
    await browser.evaluate("document.getElementById('detail').innerHTML = ''")
    box = await browser.evaluate(
        f"(() => {{ const r = document.querySelector('.arrow[data-msg=\"{target.msg_id}\"] "
        f"text.label').getBoundingClientRect(); return [r.left + r.width / 2, "
        f"r.top + r.height / 2]; }})()")
    await browser.click(*box)
    await browser.evaluate(FRAME)
    detail = await browser.evaluate("document.getElementById('detail').innerText")
    assert await browser.evaluate("document.getElementById('detail').dataset.msg") == target.msg_id
    for value in (target.performative, target.sender, target.conversation_id,
                  target.reply_with, target.in_reply_to, '"t_est"'):
        assert value in detail
    assert await browser.evaluate(
        f"document.querySelector('.arrow[data-msg=\"{target.msg_id}\"]')"
        ".classList.contains('selected')")


async def test_viewer__violation__marked_on_its_arrow_and_in_detail(browser, tmp_path):
    path = tmp_path / "bad.jsonl"
    offending = tracegen.broken_trace(path, "late-reply")
    (tmp_path / "bad.html").write_text(render_html(read_trace(path)))
    await open_page(browser, (tmp_path / "bad.html").as_uri() + f"#msg={offending}")
    assert await browser.evaluate("traceViewer.violationCount()") == 1
    marked = await browser.evaluate(
        "[...document.querySelectorAll('#canvas .arrow.violation')].map((g) => g.dataset.msg)")
    assert marked == [offending]
    assert "late-reply" in await browser.evaluate("document.getElementById('detail').innerText")
    await browser.evaluate(change("f-bad", True))
    assert (await browser.evaluate(SCAN))["seen"] == [offending]


async def test_viewer__20000_messages__all_loaded_and_only_visible_rows_drawn(browser,
                                                                                tmp_path):
    # Times are printed, not asserted: this machine is shared (speed is a benchmark's job).
    trace_path = tracegen.many_messages(tmp_path / "big.jsonl", 20_000)
    started = time.perf_counter()
    count = write_view(trace_path, tmp_path / "big.html")
    built = time.perf_counter() - started
    assert count == 20_000
    started = time.perf_counter()
    await open_page(browser, (tmp_path / "big.html").as_uri())
    loaded = time.perf_counter() - started
    assert await browser.evaluate("traceViewer.messageCount()") == 20_000
    drawn = await browser.evaluate("document.querySelectorAll('#canvas .arrow').length")
    assert 0 < drawn < 120
    # a filter over 20,000 messages and a jump to the end
    started = time.perf_counter()
    await browser.evaluate(change("f-agent", "agent-3@localhost"))
    filtered = time.perf_counter() - started
    last = read_trace(trace_path).messages
    last = [m for m in last if "agent-3@localhost" in (m.sender, *m.receivers)][-1]
    await browser.evaluate("(() => { const s = document.getElementById('scroller');"
                           " s.scrollTop = s.scrollHeight; return true; })()")
    await browser.evaluate(FRAME)
    ids = await browser.evaluate(
        "[...document.querySelectorAll('#canvas .arrow')].map((g) => g.dataset.msg)")
    assert last.msg_id in ids and len(ids) < 120
    print(f"20000 messages: page built in {built:.2f} s, loaded in {loaded:.2f} s, "
          f"filtered in {filtered:.3f} s")


def test_screenshot_script__sample_trace__png_written(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "shot.png"
    done = subprocess.run([sys.executable, str(root / "docs" / "make_screenshot.py"),
                           "--out", str(out), "--size", "800,500"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    assert Image.open(out).size == (800, 500)
