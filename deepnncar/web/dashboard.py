"""What the dashboard shows, pure: the stack's messages in, one JSON-able snapshot out (docs/web.md).

The live actor feeds it from the bus, `deepnncar replay` from a run log; the page is the same. Frames get the lane
detector's overlay (the desk client's drawing: Canny edges of the white mask, both ROIs, yellow where a lane is
found) and go out as JPEG.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from deepnncar.actuation import ActuationParams
from deepnncar.lane_detection import LaneDetectionParams, LaneDetector, overlay
from deepnncar.stats import percentiles

T_R_WINDOW = 300  # cycles behind the T_R percentiles (10 s at 30 Hz)
PLOT_WINDOW_S = 30.0  # the steering and weights plot


class Dashboard:
    def __init__(self, actuation: ActuationParams, static: dict[str, Any], trail_points: int = 3000) -> None:
        self.actuation = actuation
        self.static = static  # strategy, hal, track, ... (what does not change during a run)
        self.link: dict[str, Any] = {}
        self.trace: dict[str, Any] = {}
        self.speed_mps: float | None = None
        self.applied: dict[str, Any] = {}
        self.truth: dict[str, Any] = {}
        self.offload: dict[str, Any] = {}
        self.vmax: dict[str, Any] = {}
        self.restarts: dict[str, int] = {}
        self.temperature_c: float | None = None
        self.cycles = 0
        self.missed_deadlines = 0
        self._last_label = 0
        self.pipeline_ms: deque[float] = deque(maxlen=T_R_WINDOW)
        self.plot: deque[tuple[float, float | None, float | None, float, float, float]] = (
            deque()
        )  # (t, theta_lec, theta_cv, theta_d, w_lec, w_cv)
        self.trail: deque[tuple[float, float]] = deque(maxlen=trail_points)
        self.offtrack_points: list[tuple[float, float]] = []
        self.lap_times_s: list[float] = []
        self._lap_started: float | None = None
        self._first_truth: dict[str, Any] | None = None

    # --- input ------------------------------------------------------------------------------------------------
    def on(self, kind: str, f: dict[str, Any]) -> None:
        handler = getattr(self, f"_on_{kind}", None)
        if handler is not None:
            handler(f)

    def _on_trace(self, f: dict[str, Any]) -> None:
        label = int(f["label"])
        self.cycles += 1
        if self._last_label and label > self._last_label + 1:  # the run report's rule (deepnncar/runtime/run_stats)
            self.missed_deadlines += label - self._last_label - 1
        self._last_label = label
        self.missed_deadlines += bool(f["missed"])
        self.trace = f
        self.pipeline_ms.append((f["t_sent"] - f["t_sample"]) * 1000.0)
        t = float(f["t_sent"])
        self.plot.append((t, f.get("theta_lec"), f.get("theta_cv"), f["steering_duty"], f["w_lec"], f["w_cv"]))
        while self.plot and self.plot[0][0] < t - PLOT_WINDOW_S:
            self.plot.popleft()

    def _on_speed(self, f: dict[str, Any]) -> None:
        self.speed_mps = float(f["speed_mps"])

    def _on_actuation(self, f: dict[str, Any]) -> None:
        self.applied = f

    def _on_link_control(self, f: dict[str, Any]) -> None:
        self.link = f

    def _on_offload(self, f: dict[str, Any]) -> None:
        self.offload = f

    def _on_vmax(self, f: dict[str, Any]) -> None:
        self.vmax = f

    def _on_supervisor_status(self, f: dict[str, Any]) -> None:
        self.restarts = dict(zip(f["actors"], f["restarts"], strict=False))

    def _on_truth(self, f: dict[str, Any]) -> None:
        x, y = float(f["x"]), float(f["y"])
        first = self._first_truth
        if first is None:
            self._first_truth = first = dict(f)
            self._lap_started = float(f["time_s"])
        elif int(f["laps"]) > int(self.truth["laps"]):
            t = float(f["time_s"])
            self.lap_times_s.append(round(t - (self._lap_started or t), 2))
            self._lap_started = t
        if self.truth and int(f["out_of_track"]) > int(self.truth["out_of_track"]):
            self.offtrack_points.append((round(x, 3), round(y, 3)))
        self.truth = f
        self.temperature_c = float(f["temperature_c"])
        self.trail.append((round(x, 3), round(y, 3)))

    def on_temperature(self, celsius: float | None) -> None:
        """The HAL thermometer (the car has no world.truth)."""
        if celsius is not None:
            self.temperature_c = celsius

    # --- output -----------------------------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        tr, link, off, truth = self.trace, self.link, self.offload, self.truth
        t_r = percentiles(list(self.pipeline_ms))
        nu_duty = tr.get("throttle_duty")
        first = self._first_truth or {}
        return {
            **self.static,
            "mode": link.get("mode", self.static.get("mode")),
            "estop": link.get("estop", False),
            "reason": link.get("reason", ""),
            "recording": link.get("recording", False),
            "link_driver": link.get("driver"),
            "set_speed_mps": link.get("set_speed_mps", self.static.get("set_speed_mps")),
            "speed_mps": self.speed_mps,
            "theta_lec": tr.get("theta_lec"),
            "theta_cv": tr.get("theta_cv"),
            "theta_d": tr.get("steering_duty"),
            "w_lec": tr.get("w_lec"),
            "w_cv": tr.get("w_cv"),
            "nu_duty": nu_duty,
            "nu_mps": None if nu_duty is None else self.actuation.duty_to_speed(float(nu_duty)),
            "source": tr.get("source"),
            "lane_count": tr.get("lane_count"),
            "t_r_p50_ms": t_r["p50"],
            "t_r_p99_ms": t_r["p99"],
            "cycles": self.cycles,
            "missed_deadlines": self.missed_deadlines,
            "temperature_c": self.temperature_c,
            "forecast_c": off.get("forecast_c"),
            "offload_state": off.get("state"),
            "fog_device": off.get("device"),
            "rl_host": tr.get("rl_host"),
            "v_max_mps": self.vmax.get("v_max_mps", tr.get("v_max_mps")),
            "restarts": self.restarts,
            "steering_applied": self.applied.get("steering_duty"),
            "throttle_applied": self.applied.get("throttle_duty"),
            "car": None
            if not truth
            else {
                "x": truth["x"],
                "y": truth["y"],
                "heading": truth["heading"],
                "segment": truth["segment"],
                "speed_mps": truth["speed_mps"],
            },
            "laps": int(truth["laps"]) - int(first["laps"]) if truth else 0,
            "out_of_track": int(truth["out_of_track"]) - int(first["out_of_track"]) if truth else 0,
            "lap_times_s": self.lap_times_s,
            "offtrack_points": self.offtrack_points,
            "plot_point": list(self.plot[-1]) if self.plot else None,
        }

    def history(self) -> dict[str, Any]:
        """What a page that just connected (or a replay that seeked) needs to draw the past: trail and plot."""
        return {"trail": list(self.trail), "plot": [list(p) for p in self.plot]}


class FrameRenderer:
    """A camera frame -> JPEG bytes with the lane detector's overlay (only while someone watches)."""

    def __init__(self, lane_params: LaneDetectionParams, quality: int) -> None:
        self.lane_params = lane_params
        self.detector = LaneDetector(lane_params)
        self.quality = quality
        self.lanes: tuple[bool, bool] | None = None

    def render(self, image: np.ndarray) -> bytes | None:
        import cv2

        det = self.detector.detect(image)
        self.lanes = (det.left_lane, det.right_lane)
        drawn = overlay(image, det, self.lane_params)
        ok, jpeg = cv2.imencode(".jpg", drawn, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        return jpeg.tobytes() if ok else None


def track_geometry(track_name: str) -> dict[str, Any] | None:
    """The simulated track as polylines for the map (centerline, both tape edges, the tarp), or None."""
    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.sim.track import load_track

    try:
        track = load_track(resolve_track(track_name))
    except UserError:
        return None
    pts = track.sample(0.05)
    x, y, heading = pts[:, 1], pts[:, 2], pts[:, 3]
    half = track.half_outer_width
    nx, ny = -np.sin(heading), np.cos(heading)

    def line(xs: np.ndarray, ys: np.ndarray) -> list[list[float]]:
        return np.round(np.stack([xs, ys], 1), 3).tolist()

    return {
        "name": track.name,
        "tarp": list(track.tarp),
        "length_m": track.length_m,
        "center": line(x, y),
        "left": line(x + half * nx, y + half * ny),
        "right": line(x - half * nx, y - half * ny),
    }
