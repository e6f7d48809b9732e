"""A dashboard that requires the farm's join token (as when bound beyond loopback), on a real
farm in this process: without the token nothing is shown or done; with it (header, or once on
the page's address, then its cookie) the API and the live trace answer."""

from __future__ import annotations

import aiohttp
import pytest

from magarro.agents.dashboard import TOKEN_COOKIE, TOKEN_HEADER, FarmDashboard
from magarro.agents.farm import RenderFarm

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


async def test_dashboard_beyond_loopback__token_required_for_views_and_controls(tmp_path):
    async with RenderFarm(agents=0, runs_root=tmp_path / "runs", state_dir=tmp_path / "state") \
            as farm, FarmDashboard(farm, require_token=True) as dashboard:
        base, token = dashboard.url.rstrip("/"), farm.join_token
        async with aiohttp.ClientSession() as http:
            for method, path in (("GET", "/"), ("GET", "/api/queue"), ("GET", "/trace/"),
                                 ("POST", "/api/works")):
                async with http.request(method, base + path, json={"scene": "cornell"}) as r:
                    assert r.status == 403, path
                    assert "join token" in (await r.json())["error"]
            async with http.get(f"{base}/api/queue", headers={TOKEN_HEADER: "guess"}) as r:
                assert r.status == 403
            async with http.get(f"{base}/api/queue", headers={TOKEN_HEADER: token}) as r:
                assert r.status == 200 and (await r.json())["@type"] == "queue-status"
            # with the token: a control still must be JSON (no form from another site)
            async with http.post(f"{base}/api/works/w-x/cancel", data="x=1",
                                 headers={TOKEN_HEADER: token}) as r:
                assert r.status == 403 and "JSON" in (await r.json())["error"]
            async with http.post(f"{base}/api/works/w-x/cancel", json={},
                                 headers={TOKEN_HEADER: token}) as r:
                assert r.status == 409 and "w-x" in (await r.json())["error"]
            # a token holder cannot make the farm read a file outside serve's folder
            async with http.post(f"{base}/api/works", json={"scene": "/etc/hostname"},
                                 headers={TOKEN_HEADER: token}) as r:
                assert r.status == 403 and "must lie under" in (await r.json())["error"]
        # the page opened once with ?token=: its cookie serves the trace frame and the events
        async with aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as http:
            async with http.get(f"{base}/?token={token}") as r:
                assert r.status == 200 and TOKEN_COOKIE in r.cookies
                assert r.cookies[TOKEN_COOKIE]["httponly"] and \
                    r.cookies[TOKEN_COOKIE]["samesite"] == "Strict"
            async with http.get(f"{base}/trace/") as r:
                assert r.status == 200 and "ACL trace" in await r.text()
