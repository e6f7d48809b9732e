"""The dashboard's pure parts: who may look and act, what a submitted work may say, the preview."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from magarro.agents.dashboard import check_access, is_loopback, scene_refusal
from magarro.agents.dashboard_client import SceneSubmission
from magarro.agents.master_composition import PREVIEW_MAX_SIDE, PreviewClock, preview_png
from magarro.agents.work_progress import Finished
from magarro.ontology.rendering import Analysis, BlobRef, Rectangle, TileResult, TileSpec
from magarro.render.sample_sums import B, CHANNELS, G, R, W
from magarro.ontology.baseline import Baseline

TOKEN = "t0ken-of-the-farm"


def access(**overrides):
    facts = dict(loopback=True, token=TOKEN, presented=None, method="GET", content_type="",
                 origin=None, host="127.0.0.1:8080")
    return check_access(**{**facts, **overrides})


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("::1", True),
                                            ("localhost", True), ("0.0.0.0", False),
                                            ("192.168.1.4", False), ("farm.example", False)])
def test_bind_address__loopback_or_not(host, loopback):
    assert is_loopback(host) is loopback


def test_access__loopback_read__allowed_without_token():
    assert access() is None


@pytest.mark.parametrize("host", ["127.0.0.1:8080", "localhost:8080", "[::1]:8080", "localhost"])
def test_access__loopback_names__served(host):
    assert access(host=host) is None


def test_access__loopback_dashboard_asked_by_another_name__refused():
    # DNS rebinding: evil.example resolves to 127.0.0.1, its page reads our API same-origin
    assert "loopback names only" in access(host="evil.example:8080")


def test_access__beyond_loopback__refused_without_or_with_a_wrong_token_allowed_with_it():
    assert "join token" in access(loopback=False)
    assert "join token" in access(loopback=False, presented="guess")
    assert access(loopback=False, presented=TOKEN) is None


def test_access__control_not_json__refused():
    # a form POST from another site needs no CORS preflight: it must not act
    assert "JSON" in access(method="POST", content_type="application/x-www-form-urlencoded")
    assert access(method="POST", content_type="application/json") is None


def test_access__control_from_another_origin__refused():
    assert "another origin" in access(method="POST", content_type="application/json",
                                      origin="http://evil.example")
    assert access(method="POST", content_type="application/json",
                  origin="http://127.0.0.1:8080") is None


def test_submission__form_strings__become_typed_fields_defaults_as_magarro_submit():
    s = SceneSubmission.from_json({"scene": "cornell", "width": "64", "spp": 8, "tasks": "",
                                   "tags": ["gpu", "big"], "frames": "1-3", "priority": "-2",
                                   "max-depth": "4"})
    assert (s.width, s.spp, s.tasks, s.level, s.opt, s.tags, s.frames, s.priority,
            s.max_depth) == (64, 8, 16, 3, "N", ("gpu", "big"), "1-3", -2, 4)


@pytest.mark.parametrize("body, named", [
    ({}, "scene"), ({"scene": "  "}, "scene"), ({"scene": "x", "width": "wide"}, "width"),
    ({"scene": "x", "opt": "XXL"}, "opt"), ({"scene": "x", "frames": "9-2"}, "frames"),
    ({"scene": "x", "colour": "red"}, "colour"), ({"scene": "x", "spp": 0}, "spp"),
    ({"scene": "x", "priority": 5000}, "priority"),
    ({"scene": "x", "tags": ["no space"]}, "tags"),
    ([1, 2], "JSON object")])
def test_submission__bad_field__refused_naming_it(body, named):
    with pytest.raises(ValueError, match=named):
        SceneSubmission.from_json(body)


def _finished(task_id: str, rect: Rectangle, band: int) -> Finished:
    spec = TileSpec(scene_sha256="0" * 64, image_width=8, image_height=4, rect=rect, band=band,
                    spp=1, max_depth=2, seed=1, variant="llvm_ad_rgb")
    tile = TileResult(work_id="w", task_id=task_id, spec=spec, t_real=1.0,
                      tile=BlobRef(url="http://127.0.0.1/blobs/x", sha256="1" * 64, size=1))
    return Finished(agent="a", result=tile, t_est=None, t_real=1.0)


def test_preview__done_tiles_shown__open_ones_black():
    analysis = Analysis(work_id="w", image_width=8, image_height=4,
                        baseline=Baseline(spp=1, max_depth=2), tasks=())
    left = _finished("0", Rectangle(x=0, y=0, width=4, height=4), band=1)
    assert left.result.spec.tile.width == 5          # one column of band beyond the rect
    sums = np.zeros((4, 5, CHANNELS), dtype=np.float32)   # sample sums of the grown tile
    sums[..., [R, G, B]], sums[..., W] = 8.0, 8.0              # 8 samples of value 1
    sums[:, 4, [R, G, B]] = 2.0                                # the band: not in the rectangle
    png = preview_png(analysis, {"0": left}, {"0": sums})
    image = np.asarray(Image.open(io.BytesIO(png)))
    assert image.shape == (4, 8, 3)
    assert (image[:, :4] == 255).all() and (image[:, 4:] == 0).all()


def test_preview__large_image__scaled_to_the_limit():
    analysis = Analysis(work_id="w", image_width=2048, image_height=1024,
                        baseline=Baseline(spp=1, max_depth=2), tasks=())
    image = Image.open(io.BytesIO(preview_png(analysis, {}, {})))
    assert max(image.size) == PREVIEW_MAX_SIDE


def test_preview_clock__tiles_within_a_second__one_preview_then_the_next():
    clock = PreviewClock(interval=1.0)
    assert not clock.due(0.0)            # nothing arrived
    clock.tile_arrived()
    assert clock.due(0.0)
    clock.tile_arrived()
    assert not clock.due(0.5)            # too soon: the tile waits
    assert clock.due(1.0)                # and is shown at the next chance
    assert not clock.due(5.0)


def test_scene_root__beyond_loopback__only_scenes_under_the_serve_folder(tmp_path):
    def refused(scene, root=tmp_path):
        return scene_refusal(SceneSubmission(scene=scene), root)

    assert refused("shots/a.xml") is None and refused("cornell") is None
    assert "must lie under" in refused("/etc/passwd")
    assert "must lie under" in refused("../elsewhere/scene.xml")
    assert refused("/etc/passwd", root=None) is None          # loopback: anywhere
