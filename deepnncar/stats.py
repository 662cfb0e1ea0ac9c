"""Small statistics helpers shared by reports and benchmarks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def percentiles(values: Sequence[float], scale: float = 1.0) -> dict[str, float | None]:
    """{p50, p99} of values (times scale); None when there are no values."""
    if len(values) == 0:
        return {"p50": None, "p99": None}
    arr = np.asarray(values, dtype=float) * scale
    return {"p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99))}


def rms_rate(values: Sequence[float], times: Sequence[float]) -> float:
    """RMS of the rate of change of a signal sampled at the given times (e.g. steering deg/s)."""
    if len(values) < 2:
        return 0.0
    v = np.asarray(values, dtype=float)
    t = np.asarray(times, dtype=float)
    dt = np.diff(t)
    ok = dt > 0
    if not ok.any():
        return 0.0
    rate = np.diff(v)[ok] / dt[ok]
    return float(np.sqrt(np.mean(rate**2)))
