"""The paper's own numbers, printed beside ours in every table and figure (Ramakrishna et al., section named)."""

from __future__ import annotations

PAPER_SPEEDS_MPS: tuple[float, ...] = (0.25, 0.35, 0.45, 0.55, 0.65)

# 'Performance of the Controllers', figure 'lecperformance': out-of-track in the curved segments, 10 laps.
PAPER_CURVED_OOT: dict[str, tuple[int, ...]] = {"cv": (0, 2, 5, 8, 10), "lec": (1, 3, 3, 5, 9)}

# 'Experiments on Weighted Simplex Performance', figure 'carsimples': out-of-track on Track 1, 10 laps.
PAPER_TRACK1_OOT: dict[str, tuple[int, ...]] = {
    "cv": (2, 3, 10, 12, 13),
    "lec": (1, 3, 4, 7, 12),
    "fw": (0, 0, 1, 3, 7),
    "dw": (0, 0, 0, 1, 3),
}

# 'Speed Performance': CV and LEC average 0.29-0.39 m/s; the weighted strategies higher, DW highest.
PAPER_AVG_SPEED_BAND_MPS: tuple[float, float] = (0.29, 0.39)

# 'Inference Times' (and the logged figures of the original DeepNNCar code): mean T_R on the RPi3, ms.
PAPER_PIPELINE_TIME_MS: dict[str, float] = {"cv": 84.0, "lec": 87.0, "fw": 126.0, "dw": 130.0}

# Table 'RLWeights': (W_L, W_C) most often seen per segment of Track 1.
PAPER_SEGMENT_WEIGHTS: dict[str, dict[str, tuple[float, float]]] = {
    "dw": {"straight": (0.95, 0.05), "near_curve": (0.85, 0.15), "in_curve": (0.80, 0.20)},
    "fw": {"straight": (0.80, 0.20), "near_curve": (0.80, 0.20), "in_curve": (0.80, 0.20)},
}

# 'Experiments on Task Offloading'.
PAPER_FORECAST_MAPE_PERCENT = 0.16
PAPER_OFFLOAD_TRIGGER_C = 70.0
PAPER_OFFLOAD_SPEED_MPS = {"onboard": 0.42, "offloaded": 0.34}
PAPER_OFFLOAD_PIPELINE_TIME_MS = {"onboard": 130.0, "offloaded": 140.0}
