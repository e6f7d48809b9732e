"""The one NaN check of pixels: a tile, a task's sample sums or a stored tile with a NaN or Inf
channel is never shipped, composed or added (one bad sample would spread over the image)."""

from __future__ import annotations

import numpy as np


def nonfinite_pixels(values: np.ndarray) -> int:
    """How many pixels of an (h, w, channels) array have a NaN or Inf channel."""
    return int((~np.isfinite(values)).any(axis=-1).sum())
