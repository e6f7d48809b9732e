"""The pilot's stripes pass (render/pilot.py): its fixed cost measured once per scene object."""

from magarro.ontology.rectangle import Rectangle
from magarro.render.scene import load_scene
from magarro.scenes import Baseline


def test_stripes_pass__second_pass_of_the_scene__fixed_cost_reused_no_warm_up_renders(
        monkeypatch):
    # the first pass of a scene object warms both kernels and times a one-pixel pass (4
    # renders before its own); the continuation at the same settings reuses that fixed cost
    # (the same number, its one render); other settings or another scene object measure again
    from magarro.render import pixel_kernel
    from magarro.render.pilot import stripes_pass

    calls = []
    real = pixel_kernel.render_sums

    def counted(*args, **kwargs):
        calls.append(kwargs.get("max_depth"))
        return real(*args, **kwargs)

    monkeypatch.setattr(pixel_kernel, "render_sums", counted)

    def renders(scene, name, max_depth):
        calls.clear()
        pilot = stripes_pass(scene, "w", name, [Rectangle(0, 0, 24, 4), Rectangle(0, 8, 24, 4)],
                             spp=2, max_depth=max_depth, rr_depth=5)
        return pilot, len(calls)

    scene = load_scene("cornell", width=24, height=16, baseline=Baseline(spp=16, max_depth=6))
    first, first_renders = renders(scene, "stripes-0-of-2", 6)
    again, again_renders = renders(scene, "stripes-0-of-2-pass1", 6)
    assert (first_renders, again_renders) == (5, 1)
    assert again.fixed_seconds == first.fixed_seconds > 0
    assert renders(scene, "stripes-0-of-2", 7)[1] == 5
    other = load_scene("cornell", width=24, height=16, baseline=Baseline(spp=16, max_depth=6))
    assert renders(other, "stripes-0-of-2", 6)[1] == 5
