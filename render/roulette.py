"""The Analyst's roulette probe: each candidate rr_depth's variance and cost of one sample.

`probe(scene, depths, max_depth=)` gives, per candidate rr_depth (rules/roulette.candidates:
the Analyst passes them; the render layer does not read the rules), a `ProbeFigures`:

- variance: the relative variance of one sample. A sparse, fixed share of the image (stripes of
  `STRIPE_ROWS` rows every `STRIPE_PERIOD`: 1/8 of the pixels, spread over its height) is
  rendered through the pixel kernel's uniform launches (render_sums) in rounds A B, B A, each
  round's seed the same for every candidate (common random numbers: their first bounces see the
  same random numbers, so the ratio of their figures is less noisy than either); the halves'
  relMSE of each round, read against the image of the other rounds, times the samples a pixel.
- cost: the path-count tracer's ray queries of one sample (render/path_cost, its fitted weights)
  over a small grid, the same seed for each candidate: deterministic, so the machine's load
  does not move it. It predicts the timed ratio of no roulette over rr 5 at depth 8 (640x480,
  whole image, one thread, bench/roulette.py): cornell 1.237 against 1.227 timed, hetero 1.085
  against 1.10-1.15 (the lead's 1.09). Timed on the probe's stripes instead, the ratio spread
  1.11-1.19 (cornell, load 7) and 0.3-2.3 at 128x128: a render's fixed cost and the load's
  noise are of the size of the difference.

What it costs (hetero 640x480): 0.70-0.86 CPU s with its kernels compiled (load 4.5), 2.4 CPU s
in a fresh process and 3.7 with drjit's disk cache empty (load 10): the path-count tracer's
per-bounce kernels 1.1-1.3 CPU s a candidate cold, the two uniform kernels 0.2 each, the four
stripe renders 0.22-0.25 each.

`rules/roulette.choose` picks from these. Fewer than two candidates, or a splatting integrator
(no per-pixel sample), or the scalar variant: nothing probed, ().
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_sums import CHANNELS, resolve

STRIPE_ROWS = 4
STRIPE_PERIOD = 32      # 4 rows in 32: 1/8 of the pixels
PROBE_SPP = 2           # samples a pixel each round (one a half)
PROBE_ROUNDS = 2        # A B then B A
COST_GRID = (80, 60)    # the path-count grid (at most; an eighth of the image's sides)
COST_PATHS = 16384      # paths a candidate at least (80x60 at 4 a pixel: 19200)


class ProbeFigures(NamedTuple):
    rr_depth: int
    variance: float     # relative variance of one sample
    cost: float         # weighted ray queries of one sample (render/path_cost)


def probe_rects(width: int, height: int, *, rows: int = STRIPE_ROWS,
                period: int = STRIPE_PERIOD) -> list[Rectangle]:
    """Whole-width stripes of `rows` rows, one every `period` rows, the first centred in its
    period (an image lower than one period still gets one stripe)."""
    if width < 1 or height < 1:
        raise ValueError(f"an image of {width}x{height} has no pixel to probe")
    rows = min(rows, height)
    first = max(0, min((period - rows) // 2, height - rows))
    return [Rectangle(0, y, width, min(rows, height - y)) for y in range(first, height, period)]


def probe(scene, depths: Sequence[int], *, max_depth: int, seed: int = 0,
          spp: int = PROBE_SPP, rounds: int = PROBE_ROUNDS) -> tuple[ProbeFigures, ...]:
    """Each candidate's figures in the order of `depths` (see the module docstring), () when
    there is nothing to choose."""
    if spp < 2:
        raise ValueError(f"the probe needs at least 2 samples a pixel (two halves), got {spp}")
    if rounds < 2:
        raise ValueError(f"the probe needs at least two rounds (each one's error is read "
                         f"against the others' image), got {rounds}")
    from magarro.render.pixel_kernel import splits_by_samples

    depths = tuple(depths)
    if len(set(depths)) != len(depths) or min(depths, default=1) < 1:
        raise ValueError(f"candidate rr depths must be distinct and >= 1, got {depths}")
    if len(depths) < 2 or scene.variant.startswith("scalar") \
            or splits_by_samples(scene.integrator(max_depth, depths[0])):
        return ()
    rects = probe_rects(scene.width, scene.height)
    kept: dict[tuple[int, int], np.ndarray] = {}
    for index in range(rounds):
        for rr in (depths if index % 2 == 0 else depths[::-1]):
            sums = scene.render_sums(rects, spp=spp, seed=seed * 1000 + index,
                                     max_depth=max_depth, rr_depth=rr)
            kept[rr, index] = np.concatenate(
                [sums.data[_within(r, sums.region)].reshape(-1, CHANNELS) for r in rects]
            ).astype(np.float64)
    figures = []
    for rr in depths:
        variance = spp * float(np.mean([_relmse_elsewhere(kept, rr, index, depths, rounds)
                                        for index in range(rounds)]))
        figures.append(ProbeFigures(rr, _finite(variance),
                                    _finite(path_cost(scene, max_depth, rr, seed=seed))))
    return tuple(figures)


def path_cost(scene, max_depth: int, rr_depth: int, *, seed: int = 0) -> float:
    """Mean weighted ray queries of one sample with roulette from `rr_depth` (render/path_cost)
    over a grid of at most COST_GRID cells, at least COST_PATHS paths."""
    width = max(1, min(COST_GRID[0], scene.width // 8))
    height = max(1, min(COST_GRID[1], scene.height // 8))
    spp = max(4, math.ceil(COST_PATHS / (width * height)))
    counts = scene.path_counts(width, height, spp=spp, max_depth=max_depth, seed=seed,
                               rr_depth=rr_depth)
    return float(counts.cost().mean())


def _relmse_elsewhere(kept, rr: int, index: int, depths, rounds: int) -> float:
    """The halves' relMSE of candidate `rr`'s round `index` (render/sample_sums.pixel_error),
    each pixel's (even - odd)^2 / 4 over the squared image of the other rounds, all candidates
    together: a denominator from the same samples shrinks exactly the outliers that roulette
    makes (hetero, 4 spp: no roulette's variance 0.955 of rr 5's so, 0.84-0.86 thus; the whole
    image against the reference 0.83)."""
    from magarro.render.metrics import RELMSE_EPSILON
    from magarro.render.sample_sums import halves

    _, even, odd = halves(kept[rr, index][:, None, :])
    others = sum(kept[d, j] for d in depths for j in range(rounds) if j != index)
    image = resolve(others[:, None, :]).astype(np.float64)
    error = (even.astype(np.float64) - odd) ** 2 / 4.0 / (image ** 2 + RELMSE_EPSILON)
    return float(error.mean())


def _within(rect: Rectangle, region: Rectangle) -> tuple[slice, slice]:
    """`rect`'s slices in an array over `region` (which contains it)."""
    return (slice(rect.y - region.y, rect.y1 - region.y),
            slice(rect.x - region.x, rect.x1 - region.x))


def _finite(value: float) -> float:
    """A figure the choice can read: NaN or Inf (a probe that saw only black, or an Inf sample)
    becomes 0, which the choice never picks."""
    return float(value) if np.isfinite(value) and value >= 0 else 0.0
