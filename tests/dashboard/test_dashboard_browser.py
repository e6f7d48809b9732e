"""The dashboard of `magarro serve --web` in real headless Chromium, on a real farm: two render
agent processes, the embedded XMPP server, the Master's queue. The page loads, a work submitted
from its form appears and completes with its preview filled in, and the cancel button stops a
long work with its agents free again."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import aiohttp
import pytest
import pytest_asyncio
from chromium import Chromium
from tests.process_group import stop_group

pytestmark = [
    pytest.mark.slow,
    pytest.mark.browser,
    pytest.mark.timeout(240),
    pytest.mark.skipif(shutil.which("chromium") is None,
                       reason="chromium is not installed (make test installs Debian's chromium)"),
]

# The share of the preview's pixels that are not black, drawn through a canvas in the page.
LIT_SHARE = """(async () => {
  const img = document.querySelector('#stage img');
  const canvas = document.createElement('canvas');
  canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
  const g = canvas.getContext('2d'); g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, canvas.width, canvas.height).data;
  let lit = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 0) lit++;
  return lit / (d.length / 4);
})()"""


def _work(work_id: str) -> str:
    return f"dashboard.status().works.find((w) => w['work-id'] === {json.dumps(work_id)})"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """`magarro serve --agents 2 --threads 2 --web 0`: (the dashboard's URL, the state folder)."""
    folder = tmp_path_factory.mktemp("dashboard")
    serve = subprocess.Popen(
        [sys.executable, "-m", "magarro.agents.cli", "serve", "--agents", "2", "--threads", "2",
         "--state", str(folder / "state"), "--web", "0"], cwd=folder, env=dict(os.environ),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        seen = []
        for line in serve.stdout:
            seen.append(line)
            if line.startswith("dashboard: "):
                break
        else:
            pytest.fail("serve ended before its dashboard was up:\n" + "".join(seen))
        url = line.split()[1]
        assert url.startswith("http://127.0.0.1:"), url
        yield url, folder / "state"
    finally:
        stop_group(serve)


@pytest_asyncio.fixture(loop_scope="session", scope="module")
async def page(served):
    chromium = await Chromium(width=1500, height=950).start()
    try:
        await chromium.navigate(served[0])
        await chromium.wait_for("window.dashboard && dashboard.updates() > 0", timeout=30)
        yield chromium
    finally:
        await chromium.close()


async def _click(browser: Chromium, selector: str) -> None:
    """A real click on the element, scrolled into view first; fails if something covers it."""
    box = await browser.evaluate(
        f"(() => {{ const e = document.querySelector({json.dumps(selector)}); "
        "e.scrollIntoView({block: 'center'}); const b = e.getBoundingClientRect(); "
        "const x = b.x + b.width / 2, y = b.y + b.height / 2; "
        "return [x, y, document.elementFromPoint(x, y) === e]; })()")
    assert box[2], f"{selector} is covered at {box[:2]}"
    await browser.click(*box[:2])


async def _fill(browser: Chromium, fields: dict) -> None:
    for name, value in fields.items():
        await browser.evaluate(f"document.querySelector('#submit [name={name}]').value = "
                               f"{json.dumps(str(value))}")


async def test_dashboard__page_loads__agents_queue_and_live_trace_shown(page):
    await page.wait_for("document.querySelectorAll('#agents tbody tr').length === 2")
    agents = await page.evaluate("dashboard.status().agents.map((a) => a.name)")
    assert len(agents) == 2 and all(a.startswith("render-") for a in agents), agents
    # the live ACL trace viewer of the platform, in its frame, already shows messages
    await page.wait_for("document.getElementById('trace').contentWindow.traceViewer"
                        " && document.getElementById('trace').contentWindow"
                        ".traceViewer.messageCount() > 0", timeout=20)
    assert page.console_errors() == []


async def test_dashboard__work_submitted_from_the_form__appears_completes_preview_filled(
        page, served):
    # form: cornell 64x48, 4 tasks -> submit-work -> queue-status informs -> done
    await _fill(page, {"scene": "cornell", "width": 64, "height": 48, "spp": 8, "tasks": 4,
                       "priority": 2})
    await _click(page, "#submit-button")
    message = await page.wait_for(
        "document.getElementById('submit-msg').textContent.startsWith('queued as ') && "
        "document.getElementById('submit-msg').textContent", timeout=30)
    work_id = message.removeprefix("queued as ")
    await page.wait_for(f"!!document.querySelector('#queue tr[data-work=\"{work_id}\"]')")
    state = await page.wait_for(f"['done', 'failed'].includes({_work(work_id)}?.state) && "
                                f"{_work(work_id)}.state", timeout=150)
    assert state == "done", await page.evaluate(_work(work_id))
    work = await page.evaluate(_work(work_id))
    assert work["tasks-done"] == work["tasks-total"] == 4
    # a finished work shows its frame's image (the preview of a running one: the next test)
    await page.evaluate(f"dashboard.select({json.dumps(work_id)})")
    await page.wait_for(f"dashboard.previewSha() === {_work(work_id)}.preview?.sha256",
                        timeout=20)
    assert work["preview"]["sha256"] == work["frames"][0]["output-png"]["sha256"]
    assert await page.evaluate(LIT_SHARE) > 0.5
    # the frame's files are written where the work says
    assert (Path(work["output"]) / "out.png").is_file()
    assert Path(work["output"]).is_relative_to(served[1])
    assert page.console_errors() == []


async def test_dashboard__buttons__long_work_paused_resumed_cancelled_its_agents_free(page):
    # a long work: the preview fills in tile by tile; pause, resume, cancel mid-work ->
    # cancelled, agents idle
    answer = await page.evaluate("""fetch('/api/works', {method: 'POST',
        headers: {'Content-Type': 'application/json'},
        body: JSON.stringify({scene: 'cornell', width: 160, height: 120, spp: 4096, tasks: 24})})
        .then((r) => r.json())""")
    work_id = answer["work-id"]
    await page.evaluate(f"dashboard.select({json.dumps(work_id)})")
    # part of the image is there while other tasks are still being rendered
    await page.wait_for(f"(() => {{ const w = {_work(work_id)}; return w && w.preview && "
                        "w['tasks-done'] > 0 && w['tasks-done'] < w['tasks-total'] && "
                        "dashboard.previewSha() === w.preview.sha256; })()", timeout=150)
    lit = await page.evaluate(LIT_SHARE)
    assert 0 < lit < 1, lit
    assert await page.evaluate("document.querySelectorAll('#stage rect[data-state=done]')"
                               ".length > 0")
    for action, state in (("pause", "paused"), ("resume", "running"), ("cancel", "cancelled")):
        await _click(page, f"#queue button[data-work='{work_id}'][data-action='{action}']")
        await page.wait_for(f"{_work(work_id)}.state === '{state}'", timeout=20)
    assert await page.evaluate("document.getElementById('control-msg').textContent") == \
        f"cancel {work_id}: done"
    work = await page.evaluate(_work(work_id))
    assert work["tasks-done"] < work["tasks-total"]
    await page.wait_for("dashboard.status().agents.every((a) => a.state === 'idle')",
                        timeout=60)
    # and the retry control is offered for it now
    await page.wait_for(f"!!document.querySelector(\"#queue button[data-work='{work_id}']"
                        "[data-action='retry']\")")
    assert page.console_errors() == []


async def test_api__bad_input_and_unknown_work__answered_with_the_reason(served):
    base = served[0].rstrip("/")
    async with aiohttp.ClientSession() as http:
        async with http.post(f"{base}/api/works", json={"scene": "cornell", "spp": "many"}) as r:
            assert r.status == 400 and "spp" in (await r.json())["error"]
        async with http.post(f"{base}/api/works", json={"scene": "no-such-scene.xml"}) as r:
            assert r.status == 400 and "no-such-scene.xml" in (await r.json())["error"]
        async with http.post(f"{base}/api/works", json={"scene": "cornell", "frames": "1-3"}) as r:
            assert r.status == 400 and "$frame" in (await r.json())["error"]
        async with http.post(f"{base}/api/works/w-nobody/cancel", json={}) as r:
            assert r.status == 409 and "w-nobody" in (await r.json())["error"]
        async with http.post(f"{base}/api/works/w-nobody/cancel", data="action=cancel",
                             headers={"Content-Type": "application/x-www-form-urlencoded"}) as r:
            assert r.status == 403   # not JSON: a form on another site cannot act
        async with http.get(f"{base}/api/works/w-nobody") as r:
            assert r.status == 404
        async with http.get(f"{base}/api/queue") as r:
            assert r.status == 200 and (await r.json())["@type"] == "queue-status"
