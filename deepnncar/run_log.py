"""A run's log: every labelled sample the message buffer sent and every cycle the DMA traced.

`deepnncar up --record FILE` writes it; replaying it through the cycle with in-process controllers checks that the
actor stack and the lockstep path decide the same on the same frames (the openpilot way: replay logs, diff the
outputs).
Format: a stream of msgpack maps (kind, fields, and for samples the raw image bytes with dtype/shape); a torn last
record (a crash mid-write) is ignored on read.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgpack
import numpy as np

from deepnncar.errors import UserError

FORMAT = "deepnncar-run-log/1"
MAX_RECORD_BYTES = 64 * 1024 * 1024


class RunRecorder:
    def __init__(self, path: Path) -> None:
        try:
            self._fh: IO[bytes] = open(path, "xb")  # noqa: SIM115 - held open for the run; never overwrite
        except FileExistsError:
            raise UserError(str(path), "already exists; pick another name") from None
        except OSError as exc:
            raise UserError(str(path), f"cannot create: {exc.strerror}") from None
        self._fh.write(msgpack.packb({"kind": "header", "format": FORMAT}))

    def add(self, kind: str, fields: dict[str, Any], image: np.ndarray | None = None) -> None:
        """One bus message: its type, its fields and, for samples, the image."""
        entry: dict[str, Any] = {"kind": kind, "fields": fields}
        if image is not None:
            entry["image"] = {"dtype": str(image.dtype), "shape": list(image.shape), "data": image.tobytes()}
        self._fh.write(msgpack.packb(entry))

    def close(self) -> None:
        self._fh.close()


@dataclass(frozen=True)
class RecordedSample:
    fields: dict[str, Any]
    image: np.ndarray


def read_run_log(path: Path) -> tuple[dict[int, RecordedSample], dict[int, dict[str, Any]]]:
    """(samples by label, traces by label) from a run log."""
    samples: dict[int, RecordedSample] = {}
    traces: dict[int, dict[str, Any]] = {}
    for entry in _entries(path):
        if entry["kind"] not in ("sample", "trace"):
            continue  # world.truth, kept for the replay's track map
        label = int(entry["fields"]["label"])
        if entry["kind"] == "sample":
            img = entry["image"]
            image = np.frombuffer(img["data"], dtype=np.dtype(img["dtype"])).reshape(img["shape"])
            samples[label] = RecordedSample(entry["fields"], image)
        elif entry["kind"] == "trace":
            traces[label] = entry["fields"]
    return samples, traces


def _entries(path: Path) -> Iterator[dict[str, Any]]:
    for _offset, entry in entries_at(path):
        yield entry


def entries_at(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """(file offset, entry) of every record after the header, in file order; a torn last record ends it. The offsets
    let a replay read one frame back at a time (deepnncar/web/replay.py)."""
    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed by the with below
    except OSError as exc:
        raise UserError(str(path), f"cannot read: {exc.strerror}") from None
    with fh:
        unpacker = msgpack.Unpacker(fh, raw=False, max_buffer_size=MAX_RECORD_BYTES)
        try:
            header = next(unpacker)
        except (StopIteration, ValueError, msgpack.UnpackException):
            raise UserError(str(path), "not a deepnncar run log") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise UserError(str(path), f"not a {FORMAT} file")
        offset = unpacker.tell()
        try:
            for entry in unpacker:
                start, offset = offset, unpacker.tell()
                if isinstance(entry, dict) and isinstance(entry.get("fields"), dict):
                    yield start, entry
        except (ValueError, msgpack.UnpackException):
            return  # a torn last record
