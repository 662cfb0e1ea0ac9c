"""Speed saturation ν_MAX = d_S / T_R (paper, 'Fog Device Selection and Task Offloading', last paragraph).

d_S (safe_distance) is the closest distance to the track edge in a turn at which a decision still lets the car
turn in time (0.09 m on the paper's track); T_R (pipeline_time) is the inference pipeline time. A decision must
land within d_S of travel, so the speed must not exceed d_S / T_R. The RM turns ν_MAX into a throttle duty cap for
the decision manager.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from deepnncar.units import throttle_mps_to_duty


def v_max_mps(safe_distance_m: float, pipeline_time_s: float) -> float:
    """ν_MAX = d_S / T_R in m/s."""
    if not (safe_distance_m > 0 and math.isfinite(safe_distance_m)):
        raise ValueError(f"safe_distance must be a positive finite distance in m, got {safe_distance_m}")
    if not (pipeline_time_s > 0 and math.isfinite(pipeline_time_s)):
        raise ValueError(f"pipeline_time must be a positive finite time in s, got {pipeline_time_s}")
    return safe_distance_m / pipeline_time_s


def throttle_duty_cap(safe_distance_m: float, pipeline_time_s: float, curve: Sequence[tuple[float, float]]) -> float:
    """ν_MAX as a throttle duty % on the car's (duty %, m/s) curve; clamps to the curve's ends."""
    return throttle_mps_to_duty(v_max_mps(safe_distance_m, pipeline_time_s), curve)


class PipelineTimeWindow:
    """A robust estimate of T_R from the last n cycles: a high percentile (default p90) of the window.

    Why a percentile and not the mean: the cap must hold for the slow cycles too, so it should track the upper
    part of the distribution, which a mean under-states (half the slow cycles would overshoot d_S). A single
    outlier (a GC pause, one lost WiFi packet) moves the mean of 20 samples a lot but barely moves the p90, which
    only follows a slowdown that lasts for more than a tenth of the window — e.g. the offload's network overhead.
    """

    def __init__(self, n: int = 20, percentile: float = 90.0) -> None:
        if n < 1 or not 0.0 <= percentile <= 100.0:
            raise ValueError("n must be >= 1 and percentile in [0, 100]")
        self._samples: deque[float] = deque(maxlen=n)
        self._percentile = percentile

    def add(self, pipeline_time_s: float) -> None:
        """Record one cycle's T_R in seconds; non-positive or non-finite values are ignored."""
        if pipeline_time_s > 0 and math.isfinite(pipeline_time_s):
            self._samples.append(float(pipeline_time_s))

    def __len__(self) -> int:
        return len(self._samples)

    def estimate_s(self) -> float | None:
        """The T_R estimate in seconds, or None before the first sample."""
        if not self._samples:
            return None
        return float(np.percentile(np.fromiter(self._samples, dtype=float), self._percentile))

    def v_max_mps(self, safe_distance_m: float) -> float | None:
        """ν_MAX from the current estimate, or None (no cap yet) before the first sample."""
        t_r = self.estimate_s()
        return None if t_r is None else v_max_mps(safe_distance_m, t_r)

    def duty_cap(self, safe_distance_m: float, curve: Sequence[tuple[float, float]]) -> float | None:
        """ν_MAX as a throttle duty %, or None before the first sample."""
        t_r = self.estimate_s()
        return None if t_r is None else throttle_duty_cap(safe_distance_m, t_r, curve)
