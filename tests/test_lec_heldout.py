"""scripts/lec_heldout.py: the block bootstrap behind the shipped-vs-candidate comparison (docs/lec.md)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from deepnncar.paths import project_root


@pytest.fixture(scope="module")
def heldout():
    path = project_root() / "scripts" / "lec_heldout.py"
    spec = importlib.util.spec_from_file_location("lec_heldout", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["lec_heldout"] = module
    spec.loader.exec_module(module)
    return module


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
