"""Plain Mitsuba as the reference curve: the whole image at uniform sample counts, error vs time.

`measure_samples` renders the full image in this process (all drjit threads, the scene's baseline
depth) at each sample count, `repeats` times with different seeds, interleaved; `curve_of` keeps
the median time and the median error per count (paper_tables measures once before and once after
the real runs and merges both). `error_at_time` and `time_at_error` interpolate the curve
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
    cpu_seconds: float | None = None     # median process CPU time (None: a run before it was kept)

    def as_dict(self) -> dict:
        return asdict(self)


def measure_curve(scene, reference, *, spps, max_depth: int, repeats: int = 3) -> list[CurvePoint]:
    """Each repeat renders every sample count once (interleaved, so load drift on the shared
    machine hits every count alike); error per render against `reference`."""
    scene.render(spp=1, max_depth=max_depth, seed=1)          # compile the full-image kernel
    samples = measure_samples(scene, reference, spps=spps, max_depth=max_depth, repeats=repeats)
    return curve_of(samples)


def measure_samples(scene, reference, *, spps, max_depth: int, repeats: int, seed0: int = 0) -> list[dict]:
    from magarro.render.metrics import error_report

    out = []
    for r in range(repeats):
        for spp in spps:
            t0, c0 = time.perf_counter(), time.process_time()
            image = scene.render(spp=spp, max_depth=max_depth, seed=seed0 + 1000 * spp + r)
            seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
            err = error_report(reference, image)
            out.append({"spp": spp, "seconds": seconds, "cpu_seconds": cpu, "relmse": err.relmse,
                        "flip": err.flip})
    return out


def curve_of(samples: list[dict]) -> list[CurvePoint]:
    """Median time and error per sample count."""
    points = []
    for spp in sorted({s["spp"] for s in samples}):
        mine = [s for s in samples if s["spp"] == spp]
        points.append(CurvePoint(spp=spp, seconds=statistics.median(s["seconds"] for s in mine),
                                 relmse=statistics.median(s["relmse"] for s in mine),
                                 flip=statistics.median(s["flip"] for s in mine),
                                 seconds_all=tuple(s["seconds"] for s in mine),
                                 cpu_seconds=statistics.median(s["cpu_seconds"] for s in mine)
                                 if all("cpu_seconds" in s for s in mine) else None))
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
