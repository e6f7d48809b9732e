"""The pilot pass: profiling that is part of the image.

Each profiled task gets a few samples per pixel (1-2% of the baseline) through the same kernel
as its final render (render/pixel_kernel.py). Its time gives the task's cost per sample, its sums
(with the squared luminance) give each pixel's variance, and the sums themselves are added into
the final image by the Master: nothing is rendered twice, nothing is thrown away. The kernel is
compiled on one pixel first (untimed, reused by every later pass), so the times are rendering.
"""

from __future__ import annotations

import hashlib
import weakref
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_sums import CHANNELS, array_to_npy


def pilot_seed(work_id: str, task_id: str) -> int:
    """The pilot's seed of a task: stable, and unlike every final render's seed (those hash
    `work/task/attempt`), so the pilot's samples are independent of the final ones."""
    digest = hashlib.sha256(f"pilot/{work_id}/{task_id}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


@dataclass(frozen=True, eq=False)
class Pilot:
    seconds: tuple[float, ...]          # per task, in the order given, fixed cost taken off
    fixed_seconds: float
    region: Rectangle | None                 # what `data` covers (None: no task)
    data: np.ndarray | None             # sums (region.height, region.width, 5)
    spp: int
    kernels: int                        # kernels compiled (history on), 0 when all were reused

    def to_npy(self) -> bytes:
        return array_to_npy(self.data)


def pilot_pass(scene, work_id: str, tasks: Sequence[tuple[str, Rectangle]], *, spp: int,
               max_depth: int, rr_depth: int) -> Pilot:
    from magarro.render.pixel_kernel import kernels_built

    with kernels_built() as built:
        pilot = _pilot_pass(scene, work_id, tasks, spp=spp, max_depth=max_depth, rr_depth=rr_depth)
    return Pilot(seconds=pilot.seconds, fixed_seconds=pilot.fixed_seconds, region=pilot.region,
                 data=pilot.data, spp=spp, kernels=built.compiled)


# A scene object's fixed cost of a pass, by (max_depth, rr_depth), once measured: its kernels
# are warm then, and a later pass (the pilot's continuation, the next work's pilot) skips the
# four launches (19 ms of wall time at 640x480, more on a loaded machine) in its agent's time
# between the work-request and the first task.
_FIXED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _warm_and_fixed(scene, first: Rectangle, *, max_depth: int, rr_depth: int) -> float:
    """Both kernels warmed (untimed), then the fixed cost of a pass (launch, the full-size
    block read back), which does not scale with the samples: measured on one pixel of `first`
    and taken off each pass's time, so that the cost per sample the Master allocates with is
    the part that scales (a cost inflated by it made an allocation spend 3.5x its budget at
    160x120). Two samples: a launch of one lane is a kernel of its own (see build_kernels).
    Once per scene object and settings (`_FIXED`)."""
    from magarro.render.pixel_kernel import render_sums, warm_kernels

    known = _FIXED.setdefault(scene, {})
    if (max_depth, rr_depth) in known:
        return known[max_depth, rr_depth]
    warm_kernels(scene, max_depth=max_depth, rr_depth=rr_depth)
    one = [Rectangle(first.x, first.y, 1, 1)]
    fixed = min(render_sums(scene, one, spp=2, seed=1, max_depth=max_depth,
                            rr_depth=rr_depth).seconds for _ in range(2))
    known[max_depth, rr_depth] = fixed
    return fixed


def _pilot_pass(scene, work_id, tasks, *, spp, max_depth, rr_depth) -> Pilot:
    from magarro.render.pixel_kernel import render_sums

    if not tasks:
        return Pilot(seconds=(), fixed_seconds=0.0, region=None, data=None, spp=spp, kernels=0)
    fixed = _warm_and_fixed(scene, tasks[0][1], max_depth=max_depth, rr_depth=rr_depth)
    total = np.zeros((scene.height, scene.width, CHANNELS), dtype=np.float64)
    seconds, regions = [], []
    for task_id, rect in tasks:
        sums = render_sums(scene, [rect], spp=spp, seed=pilot_seed(work_id, task_id),
                           max_depth=max_depth, rr_depth=rr_depth)
        total[sums.region.slices] += sums.data
        seconds.append(max(sums.seconds - fixed, 0.1 * sums.seconds))
        regions.append(sums.region)
    x0, y0 = min(r.x for r in regions), min(r.y for r in regions)
    x1, y1 = max(r.x1 for r in regions), max(r.y1 for r in regions)
    region = Rectangle(x0, y0, x1 - x0, y1 - y0)
    return Pilot(seconds=tuple(seconds), fixed_seconds=fixed, region=region,
                 data=total[region.slices].astype(np.float32), spp=spp, kernels=0)


def stripes_pass(scene, work_id: str, name: str, rects: Sequence[Rectangle], *, spp: int,
                 max_depth: int, rr_depth: int) -> Pilot:
    """One pilot pass over all of `rects` in one render call (one fixed cost, one time: the
    stripes of rows of a whole-image pilot, agents/pilot_plan), seeded by `name`; its sums
    over the rectangles' bounding box grown by the filter's reach."""
    from magarro.render.pixel_kernel import kernels_built, render_sums

    if not rects:
        raise ValueError("no stripe to render")
    with kernels_built() as built:
        fixed = _warm_and_fixed(scene, rects[0], max_depth=max_depth, rr_depth=rr_depth)
        sums = render_sums(scene, list(rects), spp=spp, seed=pilot_seed(work_id, name),
                           max_depth=max_depth, rr_depth=rr_depth)
    return Pilot(seconds=(max(sums.seconds - fixed, 0.1 * sums.seconds),), fixed_seconds=fixed,
                 region=sums.region, data=sums.data.astype(np.float32), spp=spp,
                 kernels=built.compiled)
