"""The webcam (or a recorded video) through cv2.VideoCapture, delivered as 320×240 BGR frames.

Pacing: a device or a stream blocks in read() until its next frame, so it paces itself. A video *file* would be
decoded as fast as the CPU allows, so by default read() paces a file at the file's own frame rate (its
CAP_PROP_FPS, else the requested fps): a recording replays through the camera actor in real time, like the car.
Pass pace=False to read a file as fast as possible (tests, offline processing). End of file gives (False, None).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import cv2
import numpy as np

from deepnncar.errors import UserError


def _normalise_source(source: int | str) -> int | str:
    # "0" from a CLI or env var means device 0, as cv2.VideoCapture(0) would.
    if isinstance(source, str) and source.strip().isdigit():
        return int(source.strip())
    return source


def _is_file(source: int | str) -> bool:
    return isinstance(source, str) and os.path.isfile(source) and not source.startswith("/dev/")


def _looks_like_missing_path(source: int | str) -> bool:
    # On Linux device N is /dev/videoN: checking first spares the user cv2's multi-line backend warnings.
    if isinstance(source, int):
        return sys.platform.startswith("linux") and source >= 0 and not os.path.exists(f"/dev/video{source}")
    # URLs, image-sequence patterns ("%04d") and GStreamer pipelines ("!") are not paths; leave those to cv2.
    if "://" in source or "%" in source or "!" in source:
        return False
    return not os.path.exists(source)


class VideoCaptureCamera:
    """`Camera` over cv2.VideoCapture: device index, /dev/videoN, a video file, or a stream URL."""

    def __init__(
        self,
        source: int | str,
        width: int = 320,
        height: int = 240,
        fps: float = 30.0,
        *,
        pace: bool | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.source = _normalise_source(source)
        self.width = int(width)
        self.height = int(height)
        self._clock = clock
        self._sleep = sleep
        is_file = _is_file(self.source)
        if _looks_like_missing_path(self.source):
            raise UserError(f"camera {source}", "cannot open: no such file or device")
        self._cap = cv2.VideoCapture(self.source)
        if not self._cap.isOpened():
            self._cap.release()
            raise UserError(f"camera {source}", "cannot open (not connected, busy, or not a video cv2 can decode)")
        if not is_file:
            # Devices may ignore these; read() resizes whatever comes.
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
            self._cap.set(cv2.CAP_PROP_FPS, float(fps))
        file_fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0) if is_file else 0.0
        self.fps = file_fps if file_fps > 0 else float(fps)
        self._pace = is_file if pace is None else bool(pace)
        self._next_due: float | None = None

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self._pace:
            self._wait_for_due()
        ok, frame = self._cap.read()
        if not ok or frame is None:
            return False, None
        return True, self._to_bgr_size(frame)

    def _wait_for_due(self) -> None:
        period = 1.0 / self.fps
        now = self._clock()
        if self._next_due is None or now - self._next_due > period:
            # First frame, or we fell more than a frame behind: restart the schedule instead of bursting.
            self._next_due = now
        elif self._next_due > now:
            self._sleep(self._next_due - now)
        self._next_due += period

    def _to_bgr_size(self, frame: np.ndarray) -> np.ndarray:
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        elif frame.shape[2] == 4:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
        if frame.shape[0] != self.height or frame.shape[1] != self.width:
            frame = cv2.resize(frame, (self.width, self.height), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(frame, dtype=np.uint8)

    def release(self) -> None:
        self._cap.release()
