"""What a run of the actor stack measured, from the messages it traced: cycles, T_R, laps, speed, restarts.

Speed and temperature have two possible sources. `measured`: the opto-coupler actor's `opto.speed` and the car's
thermometer, what a real car has. `ground truth`: the simulated world's `world.truth`. The car HAL reports the
measured figures; the simulated HAL reports the ground truth first and the measured speed beside it."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

from deepnncar.messages import Actuation, Heartbeat, Msg, Speed, Trace, Truth, fields_of
from deepnncar.resources.offload_stats import OffloadStats
from deepnncar.stats import percentiles

KEEP_CAPTURES = 64
# One frame's path, from the stamps the cycle's messages carry (CLOCK_MONOTONIC, shared by every process):
# camera frame -> sample published (camera and MBA), sample -> each controller's answer (its t_done), the last answer
# -> command sent (the DMA), command -> PWM applied (GPIO). docs/results.md, issue 13, "Fifth pass".
FRAME_PATH = (
    "frame_to_sample",
    "sample_to_cv",
    "sample_to_lec",
    "sample_to_rl",
    "last_answer_to_command",
    "command_to_applied",
)
KEEP_LATE = 1000  # the report keeps this many late cycles and late supervisor wakes, with their times
LATE_WAKE_S = 0.25  # a gap this long between two of the supervisor's 100 ms turns: the machine (or it) stalled


MEASURED, GROUND_TRUTH = "measured", "ground truth"


class RunStats:
    def __init__(self, started_at: float = 0.0, hal: str = "sim") -> None:
        self.started_at = started_at  # monotonic time the supervisor started
        self.hal = hal
        self.offload = OffloadStats()  # resource manager: RL placement, events, nu_MAX
        self.first_actuation_t: float | None = None
        self._first_trace: Trace | None = None
        # when cycles were late (missed ticks and replies, skipped frames) and the supervisor woke late: to tell
        # machine-wide stalls from the stack's own (docs/results.md, "The 10,000-cycle run")
        self.late_cycles: list[dict[str, Any]] = []
        self.late_wakes: list[tuple[float, float]] = []
        self._period: float | None = None  # this trace's tick to tick
        self.last_frame_id: int | None = None
        self.frames_skipped = 0  # camera frames no cycle used: the pipeline fell behind the camera
        self.cycles = 0
        self.missed_deadlines = 0
        self.last_label = 0
        self.pipeline_s: list[float] = []  # T_R: sample published -> command sent
        self.period_s: list[float] = []  # tick to tick
        self.frame_to_actuation_s: list[float] = []
        self.speed_samples: list[float] = []
        self.laps = 0
        self.out_of_track = 0
        self.interventions = 0
        self.temperature_c: float | None = None  # ground truth (simulated world)
        self.measured_speeds: list[float] = []  # opto.speed, as published (opto.publish_rate_hz)
        self.measured_temperature_c: float | None = None  # the car's thermometer
        self.thermometer: str | None = None  # what the car's thermometer reads (sysfs path, vcgencmd), if any
        self.actuations = 0
        self.neutral_events: dict[str, int] = {}
        self.rejected: dict[str, int] = {}
        self.sources: dict[str, int] = {}
        self._captures: OrderedDict[int, tuple[float, float]] = OrderedDict()  # label -> (t_capture, t_sent)
        self.frame_path_s: dict[str, list[float]] = {name: [] for name in FRAME_PATH}
        self._last_tick: float | None = None
        self._first_truth: Truth | None = None
        self._truth: Truth | None = None

    def on_heartbeat(self, msg: Heartbeat) -> None:
        self.rejected[msg.name] = msg.rejected

    def on_message(self, msg: Msg, _now: float) -> None:
        if isinstance(msg, Trace):
            self._on_trace(msg)
        elif isinstance(msg, Actuation):
            self._on_actuation(msg)
        elif isinstance(msg, Truth):
            self._on_truth(msg)
        elif isinstance(msg, Speed):
            self.measured_speeds.append(msg.speed_mps)

    def on_temperature(self, celsius: float | None) -> None:
        """A reading of the car's thermometer (None: no reading this time)."""
        if celsius is not None:
            self.measured_temperature_c = celsius

    def _on_trace(self, f: Trace) -> None:
        if self._first_trace is None:
            self._first_trace = f
        self._period = None if self._last_tick is None else f.t_tick - self._last_tick
        label = f.label
        self.cycles += 1
        if self.last_label and label > self.last_label + 1:
            self.missed_deadlines += label - self.last_label - 1  # ticks that got no sample in time
            self._late(f, "tick", label - self.last_label - 1)
        self.last_label = label
        if f.missed:
            self.missed_deadlines += 1
            self._late(f, "reply", 1, missed=list(f.missed))
        self.pipeline_s.append(f.t_sent - f.t_sample)
        if self._last_tick is not None:
            self.period_s.append(f.t_tick - self._last_tick)
        self._last_tick = f.t_tick
        self.sources[f.source] = self.sources.get(f.source, 0) + 1
        self.offload.on_trace(fields_of(f))
        frame_id = f.frame_id
        if self.last_frame_id is not None and frame_id > self.last_frame_id + 1:  # (a restarted camera: from 0)
            self.frames_skipped += frame_id - self.last_frame_id - 1
            self._late(f, "skip", frame_id - self.last_frame_id - 1)
        self.last_frame_id = frame_id
        self._captures[label] = (f.t_capture, f.t_sent)
        self._frame_path(f)
        while len(self._captures) > KEEP_CAPTURES:
            self._captures.popitem(last=False)

    def _frame_path(self, f: Trace) -> None:
        """The traced cycle's share of its frame's path (the command's last hop comes with its actuation)."""
        path = self.frame_path_s
        path["frame_to_sample"].append(f.t_sample - f.t_capture)
        answers = {"cv": f.t_cv, "lec": f.t_lec, "rl": f.t_rl}
        for name, t_done in answers.items():
            if t_done is not None:
                path[f"sample_to_{name}"].append(t_done - f.t_sample)
        done = [t for t in answers.values() if t is not None]
        if done:
            path["last_answer_to_command"].append(f.t_sent - max(done))

    def _late(self, f: Trace, kind: str, n: int, **extra: Any) -> None:
        if len(self.late_cycles) < KEEP_LATE:
            period = None if self._period is None else round(1000 * self._period, 1)
            t_r = round(1000 * (f.t_sent - f.t_sample), 1)
            self.late_cycles.append({"t": f.t_tick, "kind": kind, "n": n, "period_ms": period, "t_r_ms": t_r, **extra})

    def on_supervisor_gap(self, now: float, gap_s: float) -> None:
        """The supervisor's loop came round gap_s after its previous turn (it sleeps 100 ms between turns)."""
        if gap_s >= LATE_WAKE_S and len(self.late_wakes) < KEEP_LATE:
            self.late_wakes.append((round(now, 3), round(gap_s, 3)))

    def first_cycle_marks(self) -> dict[str, float | None]:
        """The first traced cycle's frame capture, sample and command times, and the first applied command."""
        first = self._first_trace
        return {
            "first_capture_t": None if first is None else first.t_capture,
            "first_sample_t": None if first is None else first.t_sample,
            "first_command_t": None if first is None else first.t_sent,
            "first_actuation_t": self.first_actuation_t,
        }

    def _on_actuation(self, f: Actuation) -> None:
        self.actuations += 1
        if self.first_actuation_t is None and f.reason == "command":
            self.first_actuation_t = f.t_applied
        if f.neutral:
            self.neutral_events[f.reason] = self.neutral_events.get(f.reason, 0) + 1
        traced = self._captures.get(f.label)
        if traced is not None:
            captured, sent = traced
            self.frame_to_actuation_s.append(f.t_applied - captured)
            if f.reason in ("command", "stop"):  # the cycle's own command (a watchdog's neutral carries its label)
                self.frame_path_s["command_to_applied"].append(f.t_applied - sent)

    def _on_truth(self, f: Truth) -> None:
        if self._first_truth is None:
            self._first_truth = f
        self._truth = f
        first = self._first_truth
        self.laps = f.laps - first.laps
        self.out_of_track = f.out_of_track - first.out_of_track
        self.interventions = f.interventions - first.interventions
        self.temperature_c = f.temperature_c
        self.speed_samples.append(f.speed_mps)

    def ground_truth_mean_speed_mps(self) -> float | None:
        first, last = self._first_truth, self._truth
        if first is None or last is None or last.time_s <= first.time_s:
            return None
        return (last.distance_m - first.distance_m) / (last.time_s - first.time_s)

    def measured_mean_speed_mps(self) -> float | None:
        # the opto actor publishes at a fixed rate, so the mean of its readings is the time average
        return sum(self.measured_speeds) / len(self.measured_speeds) if self.measured_speeds else None

    def _on_car(self) -> bool:
        return self.hal == "car"

    def mean_speed_mps(self) -> float:
        """The run's mean speed: measured on the car, ground truth in the simulator; 0 when nothing arrived."""
        value = self.measured_mean_speed_mps() if self._on_car() else self.ground_truth_mean_speed_mps()
        return 0.0 if value is None else value

    def _speed_now(self) -> str:
        measured = f"{self.measured_speeds[-1]:4.2f}" if self.measured_speeds else "   -"
        if self._on_car():
            return f"speed {measured} m/s"
        truth = f"{self.speed_samples[-1]:4.2f}" if self.speed_samples else "   -"
        return f"speed {truth} m/s (opto {measured.strip()})"

    def _temperature_now(self) -> float | None:
        return self.measured_temperature_c if self._on_car() else self.temperature_c

    def status_line(self, elapsed_s: float, restarts: int) -> str:
        t_r = percentiles(self.pipeline_s[-300:], 1000.0)["p50"]
        t_r_text = f"{t_r:5.1f} ms" if t_r is not None else "   -   "
        celsius = self._temperature_now()
        temp = f"{celsius:4.1f}°C" if celsius is not None else "-"
        track = "" if self._on_car() else f"laps {self.laps}  out-of-track {self.out_of_track}  "  # ground truth
        return (
            f"t {elapsed_s:6.1f}s  {track}{self._speed_now()}  "
            f"T_R {t_r_text}  cycles {self.cycles}  missed {self.missed_deadlines}  restarts {restarts}  {temp}"
            + self.offload.status()
        )

    def figures(self) -> dict[str, Any]:
        """Speed and temperature, each with where it came from (`measured` or `ground truth`)."""
        on_car = self._on_car()
        temperature = self._temperature_now()
        return {
            "mean_speed_mps": self.mean_speed_mps(),
            "mean_speed_source": MEASURED if on_car else GROUND_TRUTH,
            "measured_mean_speed_mps": self.measured_mean_speed_mps(),
            "measured_speed_samples": len(self.measured_speeds),
            "ground_truth_mean_speed_mps": None if on_car else self.ground_truth_mean_speed_mps(),
            "temperature_c": temperature,
            "temperature_source": None if temperature is None else (MEASURED if on_car else GROUND_TRUTH),
            "measured_temperature_c": self.measured_temperature_c,
            "thermometer": self.thermometer,
            "ground_truth_temperature_c": None if on_car else self.temperature_c,
        }

    def _track_figures(self) -> dict[str, int | None]:
        """Laps, out-of-track and interventions come from the simulator's ground truth: null on the car."""
        if self._on_car():
            return {"laps": None, "out_of_track": None, "interventions": None}
        return {"laps": self.laps, "out_of_track": self.out_of_track, "interventions": self.interventions}

    def report(self, elapsed_s: float) -> dict[str, Any]:
        return {
            "duration_s": elapsed_s,
            **self._track_figures(),
            "cycles": self.cycles,
            "missed_deadlines": self.missed_deadlines,
            **self.figures(),
            "cycle_ms": percentiles(self.pipeline_s, 1000.0),
            "pipeline_time_ms_samples": [round(t * 1000.0, 3) for t in self.pipeline_s],
            "cycle_period_ms": percentiles(self.period_s, 1000.0),
            "frame_to_actuation_ms": percentiles(self.frame_to_actuation_s, 1000.0),
            "frame_path_ms": {name: percentiles(xs, 1000.0) for name, xs in self.frame_path_s.items()},
            "frames_skipped": self.frames_skipped,
            "late_cycles": self.late_cycles,
            "supervisor_late_wakes": self.late_wakes,
            "first_actuation_t": self.first_actuation_t,
            "first_actuation_s": None if self.first_actuation_t is None else self.first_actuation_t - self.started_at,
            "actuations": self.actuations,
            "neutral_events": self.neutral_events,
            "decision_sources": self.sources,
            "rejected_messages": self.rejected,
            "offload": self.offload.report(),
        }
