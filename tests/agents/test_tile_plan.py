"""A render agent's choice for an awarded task: its rules' settings minus what the task does not
need (pure: the shipped rule set, no Mitsuba)."""

import pytest

from magarro.agents.render_agent import expected_seconds
from magarro.agents.tile_plan import DIFFUSE_DEPTH, plan_tile
from magarro.ontology.rendering import Level, Rectangle, RenderTask, TaskOutline, check
from magarro.rules.expert import Expert
from magarro.ontology.baseline import Baseline

SHA = "ab" * 32


@pytest.fixture(scope="module")
def expert():
    return Expert.from_file()


def _task(*, c=0.5, nd=0.0, op=Level.VS, spp=64, depth=8, w=16, h=16, rr=5):
    return RenderTask(work_id="w1", task_id="t1", scene=_ref(), image_width=96, image_height=96,
                      rect=Rectangle(x=16, y=16, width=w, height=h), complexity=c,
                      neighbour_difference=nd, baseline=Baseline(spp=spp, max_depth=depth, rr_depth=rr),
                      optimisation=op, seed=7)


def _ref():
    from magarro.ontology.rendering import BlobRef
    return BlobRef(url="http://127.0.0.1:1/blobs/" + SHA, sha256=SHA, size=10)


def _outline(**kw):
    return TaskOutline(task_id="t1", rect=Rectangle(x=16, y=16, width=16, height=16),
                       complexity=0.5, **kw)


def test_plan_tile__level_vs__baseline_kept_and_spec_reproducible(expert):
    task = _task(op=Level.VS)
    plan = plan_tile(task, _outline(), expert, scene_sha256=SHA, variant="llvm_ad_rgb")
    assert (plan.spec.spp, plan.spec.max_depth) == (64, 8)
    spec = check(plan.spec)
    assert (spec.spp, spec.max_depth, spec.seed, spec.rect, spec.rr_depth) == (
        64, 8, 7, task.rect, 5)   # the roulette it was rendered with, as the spec says
    assert plan.rl is not None and plan.ls is not None and plan.ibs is not None


def test_plan_tile__level_vb__fewer_samples_never_more_than_baseline(expert):
    plan = plan_tile(_task(op=Level.VB, c=0.9, nd=0.9), _outline(), expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb")
    assert 1 <= plan.spec.spp < 64 and 1 <= plan.spec.max_depth <= 8


def test_plan_tile__background_only__depth_one_at_every_level(expert):
    for op in Level:
        plan = plan_tile(_task(op=op), _outline(background_only=True), expert,
                         scene_sha256=SHA, variant="llvm_ad_rgb")
        assert plan.spec.max_depth == 1
        assert plan.spec.rr_depth == 1
        assert any("only background" in line for line in plan.left_out)


def test_plan_tile__no_specular_in_the_scene_above_vs__depth_capped(expert):
    task = _task(op=Level.S, depth=32)
    plan = plan_tile(task, _outline(specular_fraction=0.0), expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb", scene_has_delta=False)
    assert plan.spec.max_depth <= DIFFUSE_DEPTH
    vs = plan_tile(_task(op=Level.VS, depth=32), _outline(specular_fraction=0.0), expert,
                   scene_sha256=SHA, variant="llvm_ad_rgb", scene_has_delta=False)
    assert vs.spec.max_depth == 32 and vs.left_out == ()


def test_plan_tile__diffuse_task_in_a_scene_with_glass__keeps_its_depth(expert):
    # light reaches a diffuse floor through glass elsewhere (caustics): no cap
    task = _task(op=Level.S, depth=32)
    plan = plan_tile(task, _outline(specular_fraction=0.0), expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb", scene_has_delta=True)
    unoptimised_depth = plan_tile(task, None, expert, scene_sha256=SHA,
                                  variant="llvm_ad_rgb").spec.max_depth
    assert plan.spec.max_depth == unoptimised_depth > DIFFUSE_DEPTH
    assert not any("mirror or glass" in line for line in plan.left_out)


def test_plan_tile__neighbours_agree__no_band(expert):
    plan = plan_tile(_task(op=Level.VB, nd=0.0), None, expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb")
    assert plan.spec.band == 0 and plan.spec.band == 0


def test_plan_tile__neighbours_differ__band_from_rules(expert):
    plan = plan_tile(_task(op=Level.VB, nd=1.0), None, expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb")
    assert plan.spec.band > 0 and plan.spec.tile.width > 16


def test_plan_tile__wide_band_on_a_small_task__capped_to_a_tenth_of_its_side(expert):
    # rules: Nd VB -> Ibs VB (up to 16 px); a 40x50 task keeps at most 4 px
    plan = plan_tile(_task(op=Level.N, nd=1.0, w=40, h=50), None, expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb")
    assert plan.spec.band == 4
    assert any("shorter side" in line for line in plan.left_out)
    tiny = plan_tile(_task(op=Level.N, nd=1.0, w=3, h=30), None, expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb")
    assert tiny.spec.band == 1


def test_plan_tile__unbounded_baseline_depth__kept_unbounded_at_vs(expert):
    plan = plan_tile(_task(op=Level.VS, depth=-1), _outline(), expert, scene_sha256=SHA,
                     variant="llvm_ad_rgb")
    assert plan.spec.max_depth == -1 and plan.spec.max_depth == -1
    assert plan.spec.rr_depth == 5


def test_expected_seconds__scaled_by_samples_and_band_pixels():
    # bid 2 s at 64 spp over 16x16; rendered 16 spp over 20x20
    assert expected_seconds(2.0, baseline_spp=64, spp=16, rect_px=256, tile_px=400) == \
        pytest.approx(2.0 * 0.25 * 400 / 256)


def test_plan_samples__allocated__baseline_depth_no_band_roulette_of_the_scene():
    # rules samples: the Master's samples, the baseline's depth, no band, the scene's rr_depth
    # (carried in the task's baseline)
    import msgspec

    from magarro.agents.tile_plan import plan_samples

    task = msgspec.structs.replace(_task(op=Level.VB, c=0.9, nd=0.9, rr=4), spp=300)
    plan = plan_samples(task, _outline(), scene_sha256=SHA, variant="llvm_ad_rgb")
    s = plan.spec
    assert (s.spp, s.max_depth, s.band, s.rr_depth, s.seed) == (300, 8, 0, 4, 7)
    assert check(plan.spec).rr_depth == 4 and plan.left_out == ()


def test_plan_samples__background_only__depth_kept_one_kernel():
    # an escaping camera ray ends its path at any depth: depth 1 saves nothing, costs a kernel
    import msgspec

    from magarro.agents.tile_plan import plan_samples

    task = msgspec.structs.replace(_task(), spp=10)
    plan = plan_samples(task, _outline(background_only=True), scene_sha256=SHA, variant="")
    assert plan.spec.max_depth == 8 and plan.left_out == ()


def test_plan_samples__no_allocation__clear_error():
    from magarro.agents.tile_plan import plan_samples

    with pytest.raises(ValueError, match="no allocated samples"):
        plan_samples(_task(), None, scene_sha256=SHA, variant="llvm_ad_rgb")
