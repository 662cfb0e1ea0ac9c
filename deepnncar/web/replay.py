"""A recorded run (`deepnncar up --record`, deepnncar/run_log.py) as the dashboard's source: the same page,
with pause and seek instead of the car's controls.

The log is indexed once (file offsets of the samples, the traces and world truths kept); frames are read back one at
a time, so an hour's run does not sit in memory. Time is the samples' and traces' monotonic stamps; a truth (whose
clock is the simulator's) takes the stamp of the entry before it, which is the order the supervisor heard them in.
"""

from __future__ import annotations

import bisect
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgpack
import numpy as np

from deepnncar.actuation import ActuationParams
from deepnncar.errors import UserError
from deepnncar.lane_detection import LaneDetectionParams
from deepnncar.messages import WebInput
from deepnncar.run_log import MAX_RECORD_BYTES, entries_at
from deepnncar.web.dashboard import Dashboard, FrameRenderer


@dataclass(frozen=True)
class Entry:
    t: float  # seconds from the start of the run
    kind: str
    fields: dict[str, Any]
    offset: int  # where a sample's entry starts in the file


def index_run_log(path: Path) -> list[Entry]:
    """Every sample, trace and truth of a run log, in file order, with run-relative times."""
    entries: list[Entry] = []
    t0: float | None = None
    last = 0.0
    for offset, raw in entries_at(path):
        kind, f = raw.get("kind"), raw["fields"]
        stamp = f.get("t_published") if kind == "sample" else f.get("t_sent") if kind == "trace" else None
        if isinstance(stamp, int | float):
            t0 = float(stamp) if t0 is None else t0
            last = max(last, float(stamp) - t0)
        if kind in ("sample", "trace", "truth"):
            entries.append(Entry(last, str(kind), {} if kind == "sample" else f, offset))
    if not any(e.kind == "sample" for e in entries):
        raise UserError(str(path), "has no camera samples to replay (was it written by `deepnncar up --record`?)")
    return entries


def read_image(fh: IO[bytes], offset: int) -> np.ndarray | None:
    fh.seek(offset)
    unpacker = msgpack.Unpacker(fh, raw=False, max_buffer_size=MAX_RECORD_BYTES)
    try:
        img = next(unpacker)["image"]
        return np.frombuffer(img["data"], dtype=np.dtype(img["dtype"])).reshape(img["shape"])
    except (StopIteration, KeyError, TypeError, ValueError, msgpack.UnpackException):
        return None


class ReplaySource:
    """Plays a run log at real speed; the page's pause / play / seek control it."""

    def __init__(
        self,
        path: Path,
        actuation: ActuationParams,
        lane_params: LaneDetectionParams,
        static: dict[str, Any],
        track: dict[str, Any] | None,
        jpeg_quality: int,
    ) -> None:
        self.entries = index_run_log(path)
        self.times = [e.t for e in self.entries]
        self.duration_s = self.times[-1]
        self.actuation = actuation
        self.static = {**static, "replay": True, "replay_file": path.name}
        self.track = track
        self.renderer = FrameRenderer(lane_params, jpeg_quality)
        self._fh = open(path, "rb")  # noqa: SIM115 - closed in close()
        self.t = 0.0
        self.paused = False
        self.history_seq = 0
        self.frame_seq = 0
        self.jpeg: bytes | None = None
        self._restart()
        self._clock = time.monotonic()

    def close(self) -> None:
        self._fh.close()

    def _restart(self) -> None:
        self.dashboard = Dashboard(self.actuation, self.static)
        self._next = 0  # the first entry not fed yet
        self._frame_entry = -1

    def advance(self, now: float) -> None:
        if not self.paused:
            self.t = min(self.duration_s, self.t + (now - self._clock))
        self._clock = now
        self._feed_until(self.t)

    def seek(self, t: float) -> None:
        t = min(max(0.0, t), self.duration_s)
        if t < self.t:
            self._restart()
        self.t = t
        self._feed_until(t)
        self.history_seq += 1

    def _feed_until(self, t: float) -> None:
        end = bisect.bisect_right(self.times, t)
        frame = -1
        for i in range(self._next, end):
            e = self.entries[i]
            if e.kind == "sample":
                frame = i
            else:
                self.dashboard.on(e.kind, e.fields)
        self._next = max(self._next, end)
        if frame >= 0 and frame != self._frame_entry:
            self._frame_entry = frame
            image = read_image(self._fh, self.entries[frame].offset)
            if image is not None:
                self.jpeg = self.renderer.render(image)
                self.frame_seq += 1

    # --- Source ------------------------------------------------------------------------------------------------
    def hello(self) -> dict[str, Any]:
        return {"replay": True, "track": self.track, "key_help": "", "pad_help": ""}

    def snapshot(self, _session: int) -> dict[str, Any]:
        snap = self.dashboard.snapshot()
        snap.update(
            driver="replay",
            lanes=self.renderer.lanes,
            replay_t_s=round(self.t, 2),
            replay_duration_s=round(self.duration_s, 2),
            replay_paused=self.paused,
        )
        return snap

    def history(self) -> tuple[int, dict[str, Any]]:
        return self.history_seq, self.dashboard.history()

    def frame(self) -> tuple[int, bytes | None]:
        return self.frame_seq, self.jpeg

    def connect(self, session: int) -> None:
        pass

    def disconnect(self, session: int) -> None:
        pass

    def on_input(self, _session: int, msg: WebInput) -> None:
        if msg.request in ("pause", "play"):
            self.paused = msg.request == "pause"
        if msg.seek_s is not None:
            self.seek(msg.seek_s)
