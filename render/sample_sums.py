"""Exact per-pixel sample sums: what a task renders and what the Master adds.

A render through `PixelKernel` (render/pixel_kernel.py) splats every sample with the film's
reconstruction filter; per pixel it keeps the filter-weighted sums of the radiance (R, G, B),
of the weights (W) and of the squared luminance (Q, for the variance). Sums of disjoint sample
sets of the same unbiased estimator simply add: an image composed from the sums of many tasks
is the image one render with all their samples would give (no seam, no band, no margin). The
image is R,G,B / W wherever W > 0.

`SampleSums` covers a rectangle of the image (`region`): the task's pixels grown by the filter's
reach. It travels as one float32 `.npy` array (h, w, 5), never pickled.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from magarro.render.metrics import RELMSE_EPSILON
from magarro.render.rect import Rect

CHANNELS = 5          # R, G, B, W, Q
R, G, B, W, Q = range(CHANNELS)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance, as `mi.luminance` computes it."""
    return rgb[..., 0] * 0.212671 + rgb[..., 1] * 0.715160 + rgb[..., 2] * 0.072169


@dataclass(frozen=True, eq=False)
class SampleSums:
    """Sums (region.h, region.w, 5) over `region` of an image `width` x `height`; `spp` samples
    per pixel of the task's own pixels, `seconds` of rendering, `kernels` compiled on the way."""

    region: Rect
    data: np.ndarray
    width: int
    height: int
    spp: int = 0
    seconds: float = 0.0
    kernels: int = 0
    dropped: int = 0        # samples whose radiance was NaN or Inf (zeroed, counted)

    def __post_init__(self) -> None:
        if self.data.shape != (self.region.h, self.region.w, CHANNELS):
            raise ValueError(f"sums of shape {self.data.shape} for region {self.region} "
                             f"(need {(self.region.h, self.region.w, CHANNELS)})")
        if not self.region.inside(self.width, self.height):
            raise ValueError(f"region {self.region} lies outside the {self.width}x{self.height} image")

    @property
    def nonfinite(self) -> int:
        """Pixels with a NaN or Inf sum (a kernel that let one through: never composed)."""
        return int((~np.isfinite(self.data)).any(axis=-1).sum())

    def image(self) -> np.ndarray:
        """The resolved linear RGB (h, w, 3) float32 of the region; 0 where no sample landed."""
        return resolve(self.data)

    def to_npy(self) -> bytes:
        return array_to_npy(self.data)


def resolve(data: np.ndarray) -> np.ndarray:
    """RGB / W where W > 0 (float32), 0 elsewhere."""
    weight = data[..., W]
    image = np.zeros(data.shape[:2] + (3,), dtype=np.float32)
    covered = weight > 0
    image[covered] = (data[covered][:, :3] / weight[covered][:, None]).astype(np.float32)
    return image


def pixel_variance(data: np.ndarray) -> np.ndarray:
    """Per pixel, the relative variance of one sample's luminance, Var(Y) / (mean(Y)^2 + eps),
    eps as in `metrics.relmse` (so a black pixel needs no samples, and the figure predicts that
    metric); 0 where no sample landed."""
    weight = data[..., W]
    out = np.zeros(weight.shape, dtype=np.float64)
    covered = weight > 0
    mean = luminance(data[..., :3])[covered] / weight[covered]
    second = data[..., Q][covered] / weight[covered]
    var = np.maximum(second - mean * mean, 0.0)
    out[covered] = var / (mean * mean + RELMSE_EPSILON)
    return out


def estimated_relmse(data: np.ndarray, samples: np.ndarray, *, filter_factor: float) -> float:
    """The image's expected relMSE from its samples' own variance: per pixel the variance of one
    sample over the samples per pixel, times the filter's factor (a filter-weighted mean of n
    samples has variance Var * factor / n), averaged over the pixels that have samples."""
    if samples.shape != data.shape[:2]:
        raise ValueError(f"samples map {samples.shape} for sums of {data.shape[:2]}")
    have = samples > 0
    if not have.any():
        return float("nan")
    rel = pixel_variance(data)
    return float(np.mean(filter_factor * rel[have] / samples[have]))


def array_to_npy(data: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(data, dtype=np.float32), allow_pickle=False)
    return buffer.getvalue()


def sums_from_npy(data: bytes, *, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A sums array from `.npy` bytes; a wrong dtype, rank or `shape` (h, w) is a ValueError."""
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as error:
        raise ValueError(f"not a .npy sums array: {error}") from None
    if array.dtype != np.float32 or array.ndim != 3 or array.shape[2] != CHANNELS:
        raise ValueError(f"sample sums must be float32 (h, w, {CHANNELS}), got {array.dtype} {array.shape}")
    if shape is not None and tuple(array.shape[:2]) != tuple(shape):
        raise ValueError(f"sample sums have shape {array.shape[:2]}, expected {tuple(shape)}")
    return array


class SumsAccumulator:
    """Full-image float64 sums that tasks' `SampleSums` are added into (the Master's image)."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = width, height
        self.data = np.zeros((height, width, CHANNELS), dtype=np.float64)

    def add(self, region: Rect, data: np.ndarray) -> None:
        if not region.inside(self.width, self.height):
            raise ValueError(f"region {region} lies outside the {self.width}x{self.height} image")
        if data.shape != (region.h, region.w, CHANNELS):
            raise ValueError(f"sums of shape {data.shape} for region {region}")
        if not np.isfinite(data).all():
            raise ValueError(f"sums over {region} hold NaN or Inf: not added")
        self.data[region.slices] += data

    def image(self) -> np.ndarray:
        return resolve(self.data)

    @property
    def uncovered(self) -> np.ndarray:
        return self.data[..., W] <= 0
