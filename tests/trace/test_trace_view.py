"""The viewer page as a file: self-contained, the trace embedded safely, `trace view` command."""

from __future__ import annotations

import json
import re

import tracegen

from magarro.agents.cli import main
from magarro.platform.trace_messages import trace_from_lines
from magarro.platform.trace_view import embed_json, render_html


def embedded(page: str) -> dict:
    body = re.search(r'<script id="trace-data" type="application/json">(.*?)</script>', page,
                     re.S).group(1)
    return json.loads(body)


def test_view_command__platform_run__page_with_every_message(tmp_path, capsys):
    trace_path = tracegen.platform_run(tmp_path / "run.jsonl")
    out = tmp_path / "run.html"
    assert main(["trace", "view", str(trace_path), "-o", str(out)]) == 0
    data = embedded(out.read_text())
    sends = sum(1 for line in trace_path.read_text().splitlines() if '"event":"send"' in line)
    assert len(data["messages"]) == sends
    assert data["violations"] == {}
    assert f"{sends} messages" in capsys.readouterr().out


def test_view__page__loads_nothing_from_anywhere():
    page = render_html(trace_from_lines([]))
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page, re.I)
    assert "@import" not in page and "url(" not in page
    assert "<script src" not in page and "<link" not in page
    assert "default-src 'none'" in page  # and the browser is told so


def test_view__content_closing_the_script__stays_data():
    hostile = "</script><script>alert(1)</script><!--"
    line = json.dumps({"t": 1, "event": "send", "agent": "a@x", "msg_id": "1",
                       "performative": "inform", "sender": "a@x", "receivers": ["b@x"],
                       "content": hostile})
    page = render_html(trace_from_lines([line]))
    assert hostile not in page
    assert embedded(page)["messages"][0]["content"] == hostile
    assert "<" not in embed_json({"x": "<\u2028"}) and "\u2028" not in embed_json({"x": "\u2028"})


def test_view_command__unwritable_output__exit_2(tmp_path, capsys):
    trace_path = tracegen.platform_run(tmp_path / "run.jsonl")
    assert main(["trace", "view", str(trace_path), "-o", str(tmp_path / "no" / "x.html")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_sample_trace__committed_platform_run__checks_clean(capsys):
    # tests/trace/data/platform_run.jsonl stands in for the demo's trace in docs/
    from pathlib import Path

    sample = Path(__file__).parent / "data" / "platform_run.jsonl"
    assert main(["trace", "check", str(sample)]) == 0
    assert "0 violations" in capsys.readouterr().out
