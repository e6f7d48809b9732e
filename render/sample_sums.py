"""Exact per-pixel sample sums: what a task renders and what the Master adds.

A render through the pixel kernel (render/pixel_kernel.py) splats every sample with the film's
reconstruction filter; per pixel it keeps the filter-weighted sums of the radiance (R, G, B) and
of the weights (W), of all samples and again of the odd-numbered samples of each pixel alone
(R1, G1, B1, W1). Sums of disjoint sample sets of the same unbiased estimator simply add: an
image composed from the sums of many tasks is the image one render with all their samples would
give (no seam, no band, no margin). The image is RGB / W wherever W > 0.

The two halves (even and odd samples) are independent estimates of the same image, so their
difference measures the error without a reference: relMSE of the whole is about
mean((even - odd)^2 / 4 / (image^2 + eps)). A per-sample variance from the squared radiance
instead mixes in the radiance's change across the filter's footprint (measured: 2.8x too high
at 32x24); the halves see exactly the correlation the filter makes.

`SampleSums` covers a rectangle of the image (`region`): the task's pixels grown by the filter's
reach. It travels as one float32 `.npy` array (h, w, 8), never pickled.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from magarro.render.finite import nonfinite_pixels
from magarro.render.metrics import RELMSE_EPSILON
from magarro.ontology.rectangle import Rectangle

CHANNELS = 8          # R, G, B, W of all samples, then R, G, B, W of the odd samples
R, G, B, W, R1, G1, B1, W1 = range(CHANNELS)


@dataclass(frozen=True, eq=False)
class SampleSums:
    """Sums (region.height, region.width, 5) over `region` of an image `width` x `height`; `spp` samples
    per pixel of the task's own pixels, `seconds` of rendering, `kernels` compiled on the way."""

    region: Rectangle
    data: np.ndarray
    width: int
    height: int
    spp: int = 0
    seconds: float = 0.0
    kernels: int = 0
    dropped: int = 0        # samples whose radiance was NaN or Inf (zeroed, counted)
    split_by_samples: int = 0   # > 0: a splatting integrator's task, this many spp of the whole image
    uniform_for: str = ""       # a sample map rendered as its mean, uniformly: why (its sampler)
    density: float = 0.0        # splat weight per unit area over the task's pixels (pixel_kernel)
    samples: int = 0            # samples rendered over the task's pixels

    def __post_init__(self) -> None:
        if self.data.shape != (self.region.height, self.region.width, CHANNELS):
            raise ValueError(f"sums of shape {self.data.shape} for region {self.region} "
                             f"(need {(self.region.height, self.region.width, CHANNELS)})")
        if not self.region.fits(self.width, self.height):
            raise ValueError(f"region {self.region} lies outside the {self.width}x{self.height} image")

    @property
    def nonfinite(self) -> int:
        """Pixels with a NaN or Inf sum (a kernel that let one through: never composed)."""
        return nonfinite_pixels(self.data)

    def image(self) -> np.ndarray:
        """The resolved linear RGB (h, w, 3) float32 of the region; 0 where no sample landed."""
        return resolve(self.data)

    def to_npy(self) -> bytes:
        return array_to_npy(self.data)


def resolve(data: np.ndarray) -> np.ndarray:
    """RGB / W where W > 0 (float32), 0 elsewhere (channels R, G, B, W of `data`)."""
    # one masked divide, not a boolean gather and scatter: the same values, 2.5x less CPU
    # (6 against 16 ms at 640x480; the Master resolves 6 images between the pilot and the
    # first award, and the final image at the end)
    weight = data[..., W]
    rgb = data[..., R:B + 1]
    image = np.zeros(rgb.shape, dtype=np.result_type(rgb.dtype, weight.dtype))
    np.divide(rgb, weight[..., None], out=image, where=(weight > 0)[..., None])
    return image.astype(np.float32, copy=False)


def halves(data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(image, even-half image, odd-half image), each (h, w, 3); 0 where a half has no weight."""
    odd = data[..., R1:W1 + 1]
    even = data[..., R:W + 1] - odd
    return resolve(data), resolve(even), resolve(odd)


def pixel_error(data: np.ndarray) -> np.ndarray:
    """Per pixel (h, w), the expected relMSE of the image from the difference of its halves:
    mean over channels of (even - odd)^2 / 4 / (image^2 + eps), eps as in `metrics.relmse`
    (a black pixel needs no samples). 0 where a half has no samples. Unbiased per pixel, noisy
    (one difference): average it over many pixels."""
    image, even, odd = halves(data)
    both = (data[..., W] - data[..., W1] > 0) & (data[..., W1] > 0)
    error = ((even - odd) ** 2 / 4.0 / (image.astype(np.float64) ** 2 + RELMSE_EPSILON)).mean(axis=-1)
    return np.where(both, error, 0.0)


def estimated_relmse(data: np.ndarray) -> float:
    """The image's expected relMSE against the converged image, from its own samples (the
    pixels with samples in both halves); nan when there are none."""
    both = (data[..., W] - data[..., W1] > 0) & (data[..., W1] > 0)
    if not both.any():
        return float("nan")
    return float(pixel_error(data)[both].mean())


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

    def add(self, region: Rectangle, data: np.ndarray) -> None:
        if not region.fits(self.width, self.height):
            raise ValueError(f"region {region} lies outside the {self.width}x{self.height} image")
        if data.shape != (region.height, region.width, CHANNELS):
            raise ValueError(f"sums of shape {data.shape} for region {region}")
        if not np.isfinite(data).all():
            raise ValueError(f"sums over {region} hold NaN or Inf: not added")
        self.data[region.slices] += data

    def image(self) -> np.ndarray:
        return resolve(self.data)

    @property
    def uncovered(self) -> np.ndarray:
        return self.data[..., W] <= 0
