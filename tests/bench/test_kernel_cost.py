"""bench/kernel_cost.py's spread sample map (pure)."""

import numpy as np
import pytest

from kernel_cost import random_block_map


def test_random_block_map__640x480__blocks_of_8_mean_spp_spread_up_to_8x():
    counts = random_block_map(60, 44, 32).reshape(44, 60)
    assert counts.mean() == pytest.approx(32, rel=0.02) and counts.min() >= 2
    blocks = counts[:40, :56].reshape(5, 8, 7, 8)
    assert (blocks == blocks[:, :1, :, :1]).all()          # one count per 8x8 block
    assert 3 < counts.max() / counts.min() <= 8.5
    assert np.array_equal(random_block_map(60, 44, 32), random_block_map(60, 44, 32))
