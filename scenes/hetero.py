"""`hetero`: a stage whose cost per pixel varies strongly, in the spirit of the paper's scene.

The paper renders a scene of over 100,000 faces with glass of 6 recursion levels and mirrors of
5 next to diffuse walls. Here, procedurally:

- a bumpy sphere of 100,352 triangles (diffuse, dense BVH: expensive to intersect);
- a nested glass ball: glass, an air bubble inside it, a glass marble inside that, so a ray
  through the centre crosses 6 interfaces (6 levels of transmission);
- two parallel facing mirrors at the sides, between which a ray reflects back and forth (5 and
  more levels of reflection);
- a diffuse floor and back wall, an area light, and open black sky above the stage, whose pixels
  cost one missed ray.

So background pixels cost one ray and glass and mirror pixels a full-depth path: more than 10x.
"""

from __future__ import annotations

from typing import Any

from magarro.scenes.cornell import _check_size, _require_variant
from magarro.scenes.ply import cached_bumpy_sphere_ply

DEFAULT_RINGS = 224      # 2 * 224 * 224 = 100,352 faces
DEFAULT_SEGMENTS = 224


def hetero(*, width: int = 64, height: int = 48, spp: int = 16, max_depth: int = 8, rr_depth: int = 5,
           mesh_rings: int = DEFAULT_RINGS, mesh_segments: int = DEFAULT_SEGMENTS) -> dict[str, Any]:
    """The heterogeneous stage scene dict, `width` x `height` pixels."""
    _require_variant()
    import mitsuba as mi

    _check_size(width, height)
    T = mi.ScalarTransform4f

    def diffuse(rgb):
        return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": rgb}}}

    def glass(inside: float, outside: float):
        return {"type": "dielectric", "int_ior": inside, "ext_ior": outside}

    mirror = {"type": "twosided", "bsdf": {"type": "conductor", "material": "none"}}
    mesh = cached_bumpy_sphere_ply(rings=mesh_rings, segments=mesh_segments)
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(max_depth), "rr_depth": int(rr_depth)},
        "sensor": {
            "type": "perspective", "fov": 50.0, "fov_axis": "x",
            "to_world": T().look_at(origin=[0.0, 1.1, 4.6], target=[0.0, 0.9, 0.0], up=[0.0, 1.0, 0.0]),
            "sampler": {"type": "independent", "sample_count": int(spp)},
            "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                     "rfilter": {"type": "gaussian"}, "pixel_format": "rgb", "component_format": "float32"},
        },
        "light": {"type": "rectangle",
                  "to_world": T().translate([0.0, 3.2, 0.5]).rotate([1, 0, 0], 90).scale(1.4),
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [6.0, 5.7, 5.0]}}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(4.0),
                  "bsdf": diffuse([0.7, 0.7, 0.65])},
        "back-wall": {"type": "rectangle", "to_world": T().translate([0.0, 1.0, -2.0]).scale([2.2, 1.0, 1.0]),
                      "bsdf": diffuse([0.55, 0.6, 0.7])},
        "mirror-right": {"type": "rectangle",
                         "to_world": T().translate([1.7, 0.75, 0.0]).rotate([0, 1, 0], -90).scale([2.0, 0.75, 1.0]),
                         "bsdf": mirror},
        "mirror-left": {"type": "rectangle",
                        "to_world": T().translate([-1.7, 0.75, 0.0]).rotate([0, 1, 0], 90).scale([2.0, 0.75, 1.0]),
                        "bsdf": mirror},
        "dense-mesh": {"type": "ply", "filename": str(mesh),
                       "to_world": T().translate([0.75, 0.5, -0.4]).scale(0.45),
                       "bsdf": diffuse([0.8, 0.5, 0.3])},
        "glass-outer": {"type": "sphere", "center": [-0.6, 0.55, 0.2], "radius": 0.55, "bsdf": glass(1.5, 1.0)},
        "glass-bubble": {"type": "sphere", "center": [-0.6, 0.55, 0.2], "radius": 0.38, "bsdf": glass(1.0, 1.5)},
        "glass-marble": {"type": "sphere", "center": [-0.6, 0.55, 0.2], "radius": 0.2, "bsdf": glass(1.5, 1.0)},
    }
