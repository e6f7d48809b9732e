"""The cache folder: entries reused by digest, removed least recently used first."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from magarro.render.cache import Entry, cache_root, choose_removals, clean, entries

DAY = 86400.0


def _entry(name: str, size: int, age_days: float, now: float) -> Entry:
    return Entry(path=Path(name), bytes=size, last_use=now - age_days * DAY)


def test_choose_removals__age_then_size__oldest_first():
    now = 1e9
    found = [_entry("new", 50, 0.1, now), _entry("mid", 50, 3, now), _entry("old", 50, 30, now)]
    # older than 14 days: "old"; then 100 bytes left, limit 60: "mid" (least recent) goes too
    picked = choose_removals(found, now=now, max_age_s=14 * DAY, max_bytes=60)
    assert [e.path.name for e in picked] == ["old", "mid"]


def test_choose_removals__no_limits__nothing_removed():
    now = 1e9
    assert choose_removals([_entry("a", 10**9, 400, now)], now=now, max_age_s=None,
                           max_bytes=None) == []


def test_choose_removals__size_limit_met__nothing_removed():
    now = 1e9
    found = [_entry("a", 10, 1, now), _entry("b", 10, 2, now)]
    assert choose_removals(found, now=now, max_age_s=None, max_bytes=20) == []


def _fill(root: Path) -> None:
    old = time.time() - 30 * DAY
    (root / "references").mkdir(parents=True)
    (root / "references" / "old.npy").write_bytes(b"x" * 1000)
    os.utime(root / "references" / "old.npy", (old, old))
    scene = root / "scenes" / ("a" * 64)
    (scene / "files").mkdir(parents=True)
    (scene / "files" / "scene.xml").write_text("<scene/>")
    (root / "benchmark-llvm_ad_rgb-t1.json").write_text("{}")


def test_clean__old_reference__removed_recent_scene_kept(tmp_path):
    _fill(tmp_path)
    removed, kept = clean(max_age_s=14 * DAY, max_bytes=None, cache_dir=tmp_path)
    assert [e.path.name for e in removed] == ["old.npy"]
    assert not (tmp_path / "references" / "old.npy").exists()
    assert (tmp_path / "scenes" / ("a" * 64) / "files" / "scene.xml").exists()
    assert kept == sum(e.bytes for e in entries(tmp_path))


def test_cache_clean_command__max_age_zero__everything_removed(tmp_path):
    _fill(tmp_path)
    run = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "cache", "clean",
                          "--max-age", "0", "--cache-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "removed 3 entries" in run.stdout
    assert entries(tmp_path) == []


def test_cache_clean_command__negative_size__refused(tmp_path):
    run = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "cache", "clean",
                          "--max-size", "-1", "--cache-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "--max-size must be >= 0" in run.stderr


def test_cache_root__environment__names_the_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGARRO_CACHE_DIR", str(tmp_path / "c"))
    assert cache_root() == tmp_path / "c"
