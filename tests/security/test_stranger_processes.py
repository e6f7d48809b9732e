"""Issue 11, item 2, with the real programs a stranger would run: `magarro agent` and
`magarro render --xmpp` pointed at a farm without its join token are refused by the AMS, exit
non-zero and say why (and what to give), before any render. The admission logic does not depend
on the server (the parametrised tests cover both); these run on the embedded one, to keep the
suite short.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import uuid

import pytest

pytestmark = pytest.mark.slow
MAGARRO = [sys.executable, "-m", "magarro.agents.cli"]


async def _run(*args: str, cwd, env=None) -> subprocess.CompletedProcess:
    return await asyncio.to_thread(subprocess.run, [*MAGARRO, *args], capture_output=True,
                                   text=True, timeout=120, cwd=cwd, env=env)


@pytest.mark.parametrize("xmpp", ["embedded"], indirect=True)
async def test_magarro_agent__without_the_token__refused_by_the_ams_exit_2(farm, tmp_path):
    # magarro agent --xmpp farm (no token, no $MAGARRO_JOIN_TOKEN) -> exit 2, "unauthorised"
    env = {k: v for k, v in os.environ.items() if k != "MAGARRO_JOIN_TOKEN"}
    endpoint = farm.info.endpoint
    done = await _run("agent", "--xmpp", f"{endpoint.domain}:{endpoint.port}", "--ams",
                      farm.info.ams, "--name", f"evil-{uuid.uuid4().hex[:6]}", "--threads", "1",
                      cwd=tmp_path, env=env)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "unauthorised" in done.stderr and "no join token given" in done.stderr
    assert not [a for a in await farm._master.render_agents() if a.startswith("evil-")]


@pytest.mark.parametrize("xmpp", ["embedded"], indirect=True)
async def test_magarro_render__xmpp_without_the_token__refused_before_any_work(farm, tmp_path):
    endpoint = farm.info.endpoint
    env = {k: v for k, v in os.environ.items() if k != "MAGARRO_JOIN_TOKEN"}
    done = await _run("render", "cornell", "-o", str(tmp_path / "c.png"), "--no-reference",
                      "--width", "16", "--height", "16", "--xmpp",
                      f"{endpoint.domain}:{endpoint.port}", "--ams", farm.info.ams,
                      cwd=tmp_path, env=env)
    assert done.returncode != 0
    assert "did not admit this client" in done.stderr and "unauthorised" in done.stderr
    assert not (tmp_path / "c.png").exists()
