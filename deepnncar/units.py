"""Conversions between the paper's duty-cycle percent and physical units. Used only at the edges."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def steering_duty_to_deg(duty: float, duty_range: tuple[float, float], max_deg: float) -> float:
    """Steering duty % to the paper's angle in degrees: low duty is full left (-max_deg), high is full right."""
    lo, hi = duty_range
    mid = (lo + hi) / 2.0
    return (duty - mid) / ((hi - lo) / 2.0) * max_deg


def steering_deg_to_duty(deg: float, duty_range: tuple[float, float], max_deg: float) -> float:
    lo, hi = duty_range
    mid = (lo + hi) / 2.0
    return mid + deg / max_deg * (hi - lo) / 2.0


def throttle_duty_to_mps(duty: float, curve: Sequence[tuple[float, float]]) -> float:
    """Throttle duty % to speed in m/s along a monotone piecewise-linear (duty, m/s) curve; 0 below its first point."""
    duties = np.array([p[0] for p in curve])
    speeds = np.array([p[1] for p in curve])
    if duty <= duties[0]:
        return 0.0
    return float(np.interp(duty, duties, speeds))


def throttle_mps_to_duty(speed_mps: float, curve: Sequence[tuple[float, float]]) -> float:
    """Inverse of throttle_duty_to_mps (the curve is strictly increasing in both columns)."""
    duties = np.array([p[0] for p in curve])
    speeds = np.array([p[1] for p in curve])
    return float(np.interp(speed_mps, speeds, duties))
