"""Draw docs/dashboard.png: the dashboard of `magarro serve --web` during a real render.

    .venv/bin/python docs/make_dashboard_screenshot.py [--out PNG] [--size 1500,950]

Starts `magarro serve --agents 2 --web 0` in a throw-away folder, submits a short work and a
longer one through the dashboard's API, waits until the longer one has some tiles back and
others still rendering, and captures the page in Debian's headless Chromium (no network, a
throw-away profile, its own process group: the browser of tests/trace/chromium.py). Minutes on
a cold machine (the agents benchmark themselves once).
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORKS = [{"scene": "cornell", "width": 64, "height": 48, "spp": 16, "tasks": 4, "priority": 2},
         {"scene": "hetero", "width": 200, "height": 150, "spp": 2048, "tasks": 24}]


async def shoot(url: str, out: Path, size: tuple[int, int]) -> str:
    sys.path.insert(0, str(ROOT / "tests" / "trace"))
    import aiohttp
    from chromium import Chromium

    async with aiohttp.ClientSession() as http:
        ids = []
        for work in WORKS:
            async with http.post(url + "api/works", json=work) as response:
                answer = await response.json()
                if response.status != 201:
                    raise RuntimeError(f"submit {work['scene']}: {answer}")
                ids.append(answer["work-id"])
    browser = await Chromium(width=size[0], height=size[1]).start()
    try:
        await browser.navigate(url)
        await browser.wait_for("window.dashboard && dashboard.updates() > 0", timeout=30)
        await browser.evaluate(f"dashboard.select({json.dumps(ids[-1])})")
        long_work = f"dashboard.status().works.find((w) => w['work-id'] === {json.dumps(ids[-1])})"
        await browser.wait_for(
            f"(() => {{ const w = {long_work}; return w && w['tasks-done'] >= w['tasks-total'] / 2"
            " && w.tasks.some((t) => t.state === 'assigned') && "
            "dashboard.previewSha() === w.preview?.sha256; })()", timeout=600)
        await asyncio.sleep(1.0)   # the trace frame catches up
        shot = await browser.send("Page.captureScreenshot", format="png")
        out.write_bytes(base64.b64decode(shot["data"]))
        return ids[-1]
    finally:
        await browser.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "dashboard.png")
    parser.add_argument("--size", default="1500,950", help="window size WIDTH,HEIGHT")
    args = parser.parse_args(argv)
    if shutil.which("chromium") is None:
        print("chromium is not installed (apt-get install chromium)", file=sys.stderr)
        return 2
    size = tuple(int(v) for v in args.size.split(","))
    out = args.out.resolve()
    with tempfile.TemporaryDirectory(prefix="magarro-dashboard-") as folder:
        serve = subprocess.Popen(
            [sys.executable, "-m", "magarro.agents.cli", "serve", "--agents", "2", "--state",
             f"{folder}/state", "--web", "0"], cwd=folder, env=dict(os.environ),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            for line in serve.stdout:
                if line.startswith("dashboard: "):
                    break
            else:
                print("magarro serve ended before its dashboard was up", file=sys.stderr)
                return 1
            work_id = asyncio.run(shoot(line.split()[1], out, size))
        finally:
            os.killpg(serve.pid, signal.SIGTERM)
            try:
                serve.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(serve.pid, signal.SIGKILL)
    print(f"{out}: the dashboard while {work_id} renders")
    return 0


if __name__ == "__main__":
    sys.exit(main())
