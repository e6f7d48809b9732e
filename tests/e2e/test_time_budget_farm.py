"""`magarro render --time` on a real farm: the budget is used, no agent sits idle before the
deadline (top-up passes fill it), and the image is one seamless sum of passes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

BUDGET_S = 6.0


def test_render__time_budget__agents_busy_until_the_deadline_budget_used(tmp_path):
    # 3 tasks on 2 agents: after the first two, one agent has no task left while the other
    # renders the third; it renders top-up passes instead of waiting. 96x72 at 256 spp keeps
    # the per-task cap (16x the baseline) far beyond what 6 s render.
    out = tmp_path / "t.png"
    run = subprocess.run(
        [sys.executable, "-m", "magarro.agents.cli", "render", "cornell", "-o", str(out),
         "--agents", "2", "--width", "96", "--height", "72", "--spp", "256", "--max-depth", "8",
         "--tasks", "3", "--time", str(BUDGET_S)],
        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    used = report["total_seconds"] / BUDGET_S
    # the work's own wall time: 0.98-1.0 on a quiet machine; this one is shared (load 6-10)
    assert 0.85 <= used <= 1.25, (used, report["phases_seconds"])
    assert report["biased"] == [] and report["composition"] == "sums"
    passes = [t for t in report["per_task"] if t["pass"] > 0]
    tasks = {t["task"] for t in report["per_task"]}
    assert report["top_up_passes"] == len(passes) and {t["task"] for t in passes} <= tasks
    timeline = report["timeline"]
    for agent, kinds in timeline["breakdown"].items():
        # idle: the analysis before the pilot, the auction gaps; never the last task's length
        assert kinds["idle"] < 0.25 * timeline["rendering_end"], (agent, kinds)
        assert kinds["render"] > 0.5 * timeline["rendering_end"], (agent, kinds)
    # every row of the Blackboard's work is a task or one of its passes, each rendered once
    rows = [(t["task"], t["pass"]) for t in report["per_task"]]
    assert len(rows) == len(set(rows))
