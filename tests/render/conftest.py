"""Small scenes shared by the render tests (tiny images, few samples)."""

import pytest

from magarro.render.scene import load_scene
from magarro.scenes import Baseline


@pytest.fixture(scope="session")
def cornell32():
    return load_scene("cornell", width=32, height=32, baseline=Baseline(spp=16, max_depth=6))


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGARRO_CACHE_DIR", str(tmp_path / "cache"))
