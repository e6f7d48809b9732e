"""The farm's own render agent processes are admitted without anyone seeing the token: it and
their passwords travel in their environment, never on a command line (`ps` shows those to every
user), and they verify the embedded server with its certificate. One real `magarro agent`
process, on a farm with its own embedded server.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


async def test_farm__spawned_render_agent__admitted_with_no_secret_on_its_command_line(tmp_path):
    from magarro.agents.farm import RenderFarm

    async with RenderFarm(agents=1, threads=1, runs_root=tmp_path / "runs",
                          state_dir=tmp_path / "state") as farm:
        [(jid, process)] = farm.agent_processes()
        command = Path(f"/proc/{process.pid}/cmdline").read_bytes().split(b"\0")
        secrets = farm.platform.secrets
        assert not [part for part in command if farm.join_token.encode() in part
                    or secrets.account_key.encode() in part]
        assert b"--password" not in command and b"--token" not in command
        assert str(farm.info.endpoint.certificate).encode() in command  # it verifies the server
        assert farm.platform.ams.admitted(jid)
        assert jid in await farm._master.render_agents()
