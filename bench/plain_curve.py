"""Plain Mitsuba as the reference curve: the whole image at uniform sample counts, error vs time.

`measure_curve` renders the full image in this process (all drjit threads, the scene's baseline
depth) at each sample count, `repeats` times with different seeds, and keeps the median time and
the median error against the reference. `error_at_time` and `time_at_error` interpolate the curve
in log-log space (pure; extrapolation is refused: None outside the measured range).
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import asdict, dataclass


@dataclass(frozen=True, kw_only=True)
class CurvePoint:
    spp: int
    seconds: float          # median of the repeats
    relmse: float           # median
    flip: float             # median
    seconds_all: tuple[float, ...]

    def as_dict(self) -> dict:
        return asdict(self)


def measure_curve(scene, reference, *, spps, max_depth: int, repeats: int = 3) -> list[CurvePoint]:
    from magarro.render.metrics import error_report

    scene.render(spp=1, max_depth=max_depth, seed=1)          # compile the full-image kernel
    points = []
    for spp in spps:
        times, rel, flp = [], [], []
        for r in range(repeats):
            t0 = time.perf_counter()
            image = scene.render(spp=spp, max_depth=max_depth, seed=1000 * spp + r)
            times.append(time.perf_counter() - t0)
            err = error_report(reference, image)
            rel.append(err.relmse)
            flp.append(err.flip)
        points.append(CurvePoint(spp=spp, seconds=statistics.median(times), relmse=statistics.median(rel),
                                 flip=statistics.median(flp), seconds_all=tuple(times)))
    return points


def _loglog(xs: list[float], ys: list[float], x: float) -> float | None:
    pairs = sorted((a, b) for a, b in zip(xs, ys) if a > 0 and b > 0)
    if x <= 0 or len(pairs) < 2 or not math.isfinite(x):
        return None
    if x < pairs[0][0] or x > pairs[-1][0]:
        return None
    for (x0, y0), (x1, y1) in zip(pairs, pairs[1:]):
        if x0 <= x <= x1:
            if x1 == x0:
                return y0
            f = (math.log(x) - math.log(x0)) / (math.log(x1) - math.log(x0))
            return math.exp(math.log(y0) + f * (math.log(y1) - math.log(y0)))
    return None


def error_at_time(curve: list[CurvePoint], seconds: float, *, metric: str = "relmse") -> float | None:
    """The error plain Mitsuba reaches in `seconds` (None outside the measured times)."""
    return _loglog([p.seconds for p in curve], [getattr(p, metric) for p in curve], seconds)


def time_at_error(curve: list[CurvePoint], error: float, *, metric: str = "relmse") -> float | None:
    """The time plain Mitsuba needs to reach `error` (None outside the measured errors).

    Error falls with time, so the curve is inverted on its monotone part (points sorted by time,
    each kept only if its error is below every faster point's)."""
    pts = sorted(curve, key=lambda p: p.seconds)
    mono, best = [], math.inf
    for p in pts:
        value = getattr(p, metric)
        if value < best:
            mono.append(p)
            best = value
    return _loglog([getattr(p, metric) for p in mono], [p.seconds for p in mono], error)
