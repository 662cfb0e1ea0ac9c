"""The on-car pipeline time T_R, as measured on the real DeepNNCar (scope-lab-vu/deep-nn-car): per-cycle samples on
the RPi3 for each controller set (`data/real-car/pipeline.csv`, docs/simulator.md "Latency").

A sampler replays the measured sequence from a seeded random start and wraps around at the end. Replaying, not
drawing independently, keeps both the distribution and the cycle-to-cycle correlation of the log (lag-1
autocorrelation 0.5 for the OpenCV controller and the CNN: a slow cycle tends to follow a slow cycle).
"""

from __future__ import annotations

import csv
import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from deepnncar.errors import UserError

if TYPE_CHECKING:
    from deepnncar.config import LockstepParams

PIPELINE_TIME_STREAM = 0x7E5  # the T_R sampler's own random stream, apart from the world's (same run.seed)

# which logged column stands for which strategy (paper 'Inference Times'): the OpenCV controller alone (SS), the
# LEC alone (CNN), the fixed-weighted strategy (AMSimplex; simplex runs the same two controllers), dynamic (RLSimplex)
DEFAULT_PIPELINE_COLUMNS: dict[str, str] = {
    "cv": "SS",
    "lec": "CNN",
    "simplex": "AMSimplex",
    "fw": "AMSimplex",
    "dw": "RLSimplex",
}


def load_pipeline_times(path: Path) -> dict[str, np.ndarray]:
    """Column name -> T_R samples in ms. A missing file, a bad header or a bad cell is one UserError line."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise UserError(str(path), f"cannot read: {exc.strerror}") from None
    if len(rows) < 2 or not all(name.strip() for name in rows[0]):
        raise UserError(str(path), "needs a header row of column names and at least one row of samples")
    header = [name.strip() for name in rows[0]]
    columns: dict[str, list[float]] = {name: [] for name in header}
    for line, row in enumerate(rows[1:], start=2):
        for name, cell in zip(header, row, strict=False):
            if not cell.strip():
                continue
            try:
                value = float(cell)
            except ValueError:
                raise UserError(str(path), f"line {line}, column {name}: {cell!r} is not a number") from None
            if not (math.isfinite(value) and 0.0 < value <= 2000.0):
                raise UserError(str(path), f"line {line}, column {name}: {value} ms is outside (0, 2000]")
            columns[name].append(value)
    return {name: np.asarray(values, dtype=float) for name, values in columns.items() if values}


class PipelineTimeSampler:
    """T_R per cycle: replays `samples_ms` from a random start (seeded), wrapping around."""

    def __init__(self, samples_ms: Sequence[float] | np.ndarray, rng: np.random.Generator) -> None:
        self._samples_s = np.asarray(samples_ms, dtype=float) / 1000.0
        if self._samples_s.size == 0:
            raise ValueError("no pipeline-time samples")
        self._index = int(rng.integers(self._samples_s.size))

    def next_s(self) -> float:
        value = float(self._samples_s[self._index])
        self._index = (self._index + 1) % self._samples_s.size
        return value


class ConstantPipelineTime:
    """The same T_R every cycle (the paper's mean figures; tests that need exact timing)."""

    def __init__(self, pipeline_time_s: float) -> None:
        self._value = float(pipeline_time_s)

    def next_s(self) -> float:
        return self._value


def sampler_from(params: LockstepParams, strategy: str, seed: int) -> PipelineTimeSampler | ConstantPipelineTime:
    """The strategy's T_R per cycle from the config's lockstep section: the measured log, or its constant."""
    if params.pipeline_time == "constant":
        return ConstantPipelineTime(params.pipeline_time_ms[strategy] / 1000.0)
    columns = load_pipeline_times(Path(params.pipeline_time_file))
    column = params.pipeline_time_columns[strategy]
    if column not in columns:
        raise UserError(params.pipeline_time_file, f"no column {column!r} (lockstep.pipeline_time_columns.{strategy})")
    return PipelineTimeSampler(columns[column], np.random.default_rng([seed, PIPELINE_TIME_STREAM]))


class CommandHold:
    """`deepnncar up --hold-pipeline-time` on the simulated HAL: each command waits until its cycle's sampled T_R
    has passed since its tick, so the stack acts at the Pi's timing. A command whose tick falls inside a cycle still
    being held is dropped: on the Pi that cycle would not have started yet (the DMA starts a cycle after the last)."""

    def __init__(self, sampler: PipelineTimeSampler | ConstantPipelineTime) -> None:
        self._sampler = sampler
        self._busy_until = -math.inf

    def release_time(self, t_tick: float) -> float | None:
        """When to apply the command ticked at t_tick (same clock), or None to drop it."""
        if t_tick < self._busy_until:
            return None
        self._busy_until = t_tick + self._sampler.next_s()
        return self._busy_until


class CaptureQueue:
    """The paper's car's camera path, online: which frame each pipeline cycle starts on.

    The authors' code (scope-lab-vu/deep-nn-car, `AutonomousDriving/Autonomous.py`; docs/simulator.md "Latency"): a
    camera thread loops on `cv2.VideoCapture.read()` and puts each frame into a one-slot blocking queue
    (`Queue(maxsize=1)`). OpenCV's V4L2 backend has a ring of `n_buffers` driver buffers (4 unless
    CAP_PROP_BUFFERSIZE is set, and the code does not set it): the webcam fills a free one every `period_s` (a frame
    with no free buffer is dropped); `read()` gives back the buffer it returned last time and dequeues the oldest
    filled one. With `buffer_actor`, the buffer actor takes a frame from the queue as soon as it has published the
    last one and holds it until the next cycle's tick. A pipeline slower than the camera therefore finds every
    buffer full of frames taken just after past reads and works on a frame several cycles old. Exposure and USB
    transfer come on top (not included here). Times are seconds on one clock; the camera's frames are at multiples
    of `period_s`.

    With `camera_thread=False` the pipeline's own loop calls `read()` once per cycle, with no camera thread, no
    one-slot queue and no buffer actor, as the authors' single-process driving server does (scope-lab-vu/deep-nn-car,
    `DeepNNCar/DeepNNCar.py`, `auto()`: `Camera.captureImage()` then the controller, each cycle): the cycle works
    on the oldest filled driver buffer, taken just after the read `n_buffers - 1` cycles earlier.
    """

    def __init__(
        self, n_buffers: int = 4, period_s: float = 1.0 / 30.0, buffer_actor: bool = True, camera_thread: bool = True
    ) -> None:
        if n_buffers < 2 or period_s <= 0.0:
            raise ValueError("need at least two driver buffers and a positive frame period")
        self._period, self._buffer_actor, self._camera_thread = period_s, buffer_actor, camera_thread
        self._filled: deque[float] = deque()
        self._free, self._held, self._next_capture = n_buffers, False, 0.0
        self._slot: float | None = None  # capture time of the frame in the one-slot queue
        self._slot_ready = self._hand_ready = 0.0
        self._in_hand = 0.0  # the frame the camera thread is blocked with
        self._holding = 0.0  # the frame the buffer actor holds for the next tick

    def take(self, now: float) -> tuple[float, float]:
        """A cycle starts at `now`: (capture time of its frame, when it could start: later than `now` only if the
        pipeline would have had to wait for a frame)."""
        if not self._camera_thread:
            return self._read(now)
        if self._slot is None:  # the first cycle: the camera thread starts with the pipeline
            self._slot, self._slot_ready = self._read(now)
            self._in_hand, self._hand_ready = self._read(self._slot_ready)
            if self._buffer_actor:
                self._holding, now = self._get(now)
        if not self._buffer_actor:
            return self._get(now)
        frame = self._holding  # publish the frame held since the last cycle, then take the next one to hold
        self._holding, now = self._get(now)
        return frame, now

    def _capture(self, upto: float) -> None:
        while self._next_capture <= upto:
            if self._free:
                self._free -= 1
                self._filled.append(self._next_capture)
            self._next_capture += self._period

    def _read(self, now: float) -> tuple[float, float]:
        """(capture time of the frame read, time read() returns)."""
        self._capture(now)
        if self._held:
            self._free += 1  # the buffer handed out last time goes back to the driver
        self._held = True
        if not self._filled:
            self._capture(self._next_capture)  # a buffer is free: wait for the next frame
        taken = self._filled.popleft()
        return taken, max(now, taken)

    def _get(self, now: float) -> tuple[float, float]:
        """The consumer takes the queued frame (waiting for one); the thread puts the one in hand, reads the next."""
        assert self._slot is not None
        now = max(now, self._slot_ready)
        frame = self._slot
        self._slot, self._slot_ready = self._in_hand, max(now, self._hand_ready)
        self._in_hand, self._hand_ready = self._read(self._slot_ready)
        return frame, now


def capture_queue_frame_ages(
    cycle_s: Sequence[float] | np.ndarray,
    n_buffers: int = 4,
    period_s: float = 1.0 / 30.0,
    buffer_actor: bool = True,
    camera_thread: bool = True,
) -> np.ndarray:
    """Replays per-cycle pipeline times `cycle_s` through the CaptureQueue from time 0: how old (s, from capture)
    each cycle's frame is when the cycle starts (a cycle waits when no frame is there yet)."""
    queue = CaptureQueue(n_buffers, period_s, buffer_actor, camera_thread)
    now, ages = 0.0, []
    for t_r in cycle_s:
        frame, now = queue.take(now)
        ages.append(now - frame)
        now += float(t_r)
    return np.asarray(ages)
