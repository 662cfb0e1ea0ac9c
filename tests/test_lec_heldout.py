"""scripts/lec_heldout.py: the block bootstrap behind the shipped-vs-candidate comparison (docs/lec.md)."""

from __future__ import annotations

import numpy as np
import pytest
from script_module import load_script


@pytest.fixture(scope="module")
def heldout():
    return load_script("lec_heldout")


def test_bootstrap_of_a_constant_is_that_constant(heldout) -> None:
    block = np.repeat(np.arange(10), 6)
    assert heldout.block_bootstrap(np.full(60, 0.2), block, 200, seed=0) == pytest.approx((0.2, 0.2))


def test_bootstrap_resamples_blocks_not_frames(heldout) -> None:
    """Two blocks, one all 0 and one all 1: a frame-level bootstrap would give a narrow interval around 0.5; whole
    blocks give means of 0, 0.5 or 1 only."""
    values = np.r_[np.zeros(60), np.ones(60)]
    block = np.repeat([0, 1], 60)
    lo, hi = heldout.block_bootstrap(values, block, 2000, seed=0)
    assert (lo, hi) == (0.0, 1.0)
