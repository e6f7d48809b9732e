"""Issue 11, item 20: the example client of docs/acl-over-xmpp.md works as documented.

It runs as its own process against a farm on each server: STARTTLS verified against the farm's
self-signed certificate, admitted with the join token file, a DF registration and search. Without
the certificate it fails on TLS (the server is not trusted blindly); without the right token the
AMS refuses it. The not-understood text the document quotes is the one the DF really sends.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "docs" / "examples" / "acl_client.py"
DOCUMENT = ROOT / "docs" / "acl-over-xmpp.md"


async def _run(farm, *extra: str, token_file: Path | None = None) -> subprocess.CompletedProcess:
    """Runs the example in its own process (in a thread: the farm runs on this event loop)."""
    endpoint = farm.info.endpoint
    command = [sys.executable, str(EXAMPLE), "--server", f"{endpoint.domain}:{endpoint.port}",
               "--token-file", str(token_file or farm.info.token_file), "--ams", farm.info.ams,
               "--df", farm.info.df, "--service", f"example-{uuid.uuid4().hex[:6]}", *extra]
    return await asyncio.to_thread(subprocess.run, command, capture_output=True, text=True,
                                   timeout=60)


async def test_example_client__certificate_and_token__admitted_registers_and_finds_itself(
        farm, xmpp):
    done = await _run(farm, "--ca-file", str(xmpp.certificate))
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [json.loads(line) for line in done.stdout.splitlines()]
    assert [line["performative"] for line in lines] == ["inform"] * 3
    assert lines[0]["to"] == farm.info.ams and lines[0]["content"]["@type"] == "done"
    [found] = lines[2]["content"]["items"]
    assert found["services"][0]["name"] == "hand-written"


async def test_example_client__without_the_farms_certificate__fails_on_tls(farm):
    done = await _run(farm)  # the system's trust store does not know the farm's self-signed cert
    assert done.returncode == 1
    assert "TLS" in done.stderr and "certificate" in done.stderr


async def test_example_client__wrong_join_token__refused_by_the_ams(farm, xmpp, tmp_path):
    wrong = tmp_path / "token"
    wrong.write_text("not-the-token-" + "x" * 40)
    done = await _run(farm, "--ca-file", str(xmpp.certificate), token_file=wrong)
    assert done.returncode == 1
    [line] = [json.loads(line) for line in done.stdout.splitlines()]
    assert line["performative"] == "refuse" and line["content"]["reason"] == "unauthorised"


def _documented_exchange() -> tuple[str, dict]:
    """The request content and the not-understood content quoted in the document."""
    text = DOCUMENT.read_text()
    block = re.search(r"<!-- checked by tests/security/test_example_client.py -->\s*```text\n"
                      r"(.*?)```", text, re.S)
    assert block, "the document's checked example is missing"
    fields = dict(line.split(" ", 1) for line in block.group(1).strip().splitlines())
    return fields["request"], json.loads(fields["not-understood"])


async def test_document__quoted_not_understood__is_what_the_df_answers(farm, connect):
    request, expected = _documented_exchange()
    agent = await connect()
    joined = await agent.request(farm.info.ams, {"@type": "register", "description": {
        "@type": "ams-agent-description", "name": str(agent.boundjid.bare)}},
        **{"X-join-token": farm.join_token})
    assert joined["performative"] == "inform"
    reply = await agent.request(farm.info.df, request)
    assert reply["performative"] == "not-understood"
    assert json.loads(reply["content"]) == expected
