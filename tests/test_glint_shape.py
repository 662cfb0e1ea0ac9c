"""The glints' shape measure (scripts/glint_shape.py, docs/simulator.md "Sixth pass"): elongation, orientation and
autocorrelation of known shapes."""

from __future__ import annotations

import numpy as np
import pytest
from script_module import load_script


@pytest.fixture(scope="module")
def gs():
    return load_script("glint_shape")


def test_a_vertical_streak_is_elongated_and_vertical_a_square_is_round(gs) -> None:
    mask = np.zeros((30, 30), bool)
    mask[2:14, 5] = True  # 12 x 1 px: moments 144/12 against 1/12 -> elongation 12
    mask[20:24, 20:24] = True
    streak, square = sorted(gs.component_shapes(mask, 2), key=lambda c: -c["elongation"])
    assert streak["elongation"] == pytest.approx(12.0)
    assert streak["angle_deg"] == pytest.approx(90.0)
    assert square["elongation"] == pytest.approx(1.0)
    summary = gs.summarise([streak, square])
    assert summary["share_vertical_streaks"] == pytest.approx(12 / 28)
    assert summary["share_horizontal_streaks"] == 0.0


def test_autocorrelation_is_longer_along_a_streak(gs) -> None:
    mask = np.zeros((60, 60), bool)
    for c in range(3, 60, 7):
        mask[10:40, c] = True  # vertical lines 30 px long, 1 px wide
    ac = gs.autocorrelation(mask)
    assert ac["half_width_vertical"] > 5.0  # LAGS: it stays above 0.5 over every lag measured
    assert ac["half_width_horizontal"] < 1.0  # one pixel wide: gone at lag 1
