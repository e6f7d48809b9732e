"""A task's sample map: samples per pixel for each block of its rectangle. Pure (numpy).

The Master decides the map before the pass is rendered (agents/sample_plan.py, from the
pilot), so no sample chooses its own weight; it travels as `SampleMap` on the render-task (a
few hundred numbers: one count per block of `block` x `block` pixels, row by row, the blocks
anchored at the rectangle's corner, the last row and column cut by its edge). The agent expands
it to one count per pixel, in `pixel_table([rect])` order, for the pixel kernel.
"""

from __future__ import annotations

import numpy as np

from magarro.ontology.rectangle import Rectangle

MAX_BLOCKS = 1024          # numbers per map at most: the block grows for a large task
MIN_BLOCK = 8              # pixels: a block's pilot variance pools 64 pixels at least


def block_size(rect: Rectangle) -> int:
    """The block side for `rect`: MIN_BLOCK, doubled until the map has at most MAX_BLOCKS."""
    size = MIN_BLOCK
    while -(-rect.width // size) * -(-rect.height // size) > MAX_BLOCKS:
        size *= 2
    return size


def grid(rect: Rectangle, block: int) -> tuple[int, int]:
    """(rows, columns) of blocks over `rect`."""
    return -(-rect.height // block), -(-rect.width // block)


def pooled(values: np.ndarray, rect: Rectangle, block: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean of `values` over each block of `rect`, pixels of each block), both (rows, cols);
    `values` is a full-image (h, w) array."""
    rows, cols = grid(rect, block)
    part = np.asarray(values, dtype=np.float64)[rect.slices]
    padded = np.zeros((rows * block, cols * block))
    mask = np.zeros_like(padded)
    padded[:rect.height, :rect.width] = part
    mask[:rect.height, :rect.width] = 1.0
    sums = padded.reshape(rows, block, cols, block).sum(axis=(1, 3))
    pixels = mask.reshape(rows, block, cols, block).sum(axis=(1, 3))
    return sums / np.maximum(pixels, 1.0), pixels


def expand(counts: np.ndarray, rect: Rectangle, block: int) -> np.ndarray:
    """One count per pixel of `rect`, row by row (the order of `pixel_table([rect])`)."""
    counts = np.asarray(counts)
    rows, cols = grid(rect, block)
    if counts.shape != (rows, cols):
        raise ValueError(f"a sample map of {counts.shape} blocks for a {rect.width}x{rect.height} "
                         f"rectangle in blocks of {block} (needs {(rows, cols)})")
    ys = np.arange(rect.height) // block
    xs = np.arange(rect.width) // block
    return counts[ys[:, None], xs[None, :]].ravel()
