"""Driving datasets for the LEC: a crash-safe recorder and readers for our format and Donkeycar's "tub v2".

Our format (docs/dataset.md): `manifest.json` (format name + version), `images/NNNNNN.jpg` each written atomically,
and `records.jsonl`, one JSON object per line, appended with a single write and fsynced before `write()` returns.
A record is acknowledged once its line (with its newline) is on disk; an unterminated last line is a write that a
crash interrupted: readers ignore it and never touch the file. Only a recorder re-opening the dataset to append cuts
that unacknowledged tail, so its next line starts cleanly.

Torch-free: the desk client (gamepad) uses the same recorder.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from deepnncar.errors import UserError
from deepnncar.lec.preprocess import STEERING_DUTY_RANGE, THROTTLE_DUTY_RANGE

FORMAT_NAME = "deepnncar-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
RECORDS = "records.jsonl"
IMAGES = "images"
IMAGE_FORMATS = ("jpg", "png")
RESERVED_KEYS = ("index", "image", "steering_duty", "throttle_duty", "speed_mps", "time_s")
TUB_REQUIRED_KEYS = ("cam/image_array", "user/angle", "user/throttle")
TUB_DEFAULT_HZ = 20.0  # Donkeycar's drive loop rate, used when a tub record has no timestamp


@dataclass(frozen=True)
class Record:
    """One labelled frame. Duties are percent; speed_mps is None when the source did not measure it (tub v2)."""

    image_path: Path
    steering_duty: float
    throttle_duty: float
    speed_mps: float | None
    time_s: float
    extra: Mapping[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------------------- writing


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_bytes_atomic(path: Path, data: bytes, durable: bool = True) -> None:
    """Write a file so readers see either nothing or all of it: temp file in the same dir, fsync, os.replace."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        if durable:
            os.fsync(f.fileno())
    os.replace(tmp, path)
    if durable:
        _fsync_dir(path.parent)


def _split_complete_lines(data: bytes) -> tuple[list[bytes], int]:
    """The newline-terminated lines of data and the byte length they cover (an unterminated tail is excluded)."""
    end = data.rfind(b"\n") + 1
    lines = data[:end].split(b"\n")[:-1] if end else []
    return lines, end


class DatasetRecorder:
    """Append-only, crash-safe recorder. A record whose write() returned survives kill -9 (and, with durable=True,
    power loss). Opening an existing dataset of this format appends to it; any other non-empty dir is refused."""

    def __init__(
        self, directory: str | Path, image_format: str = "jpg", jpeg_quality: int = 95, durable: bool = True
    ) -> None:
        if image_format not in IMAGE_FORMATS:
            raise ValueError(f"image_format must be one of {IMAGE_FORMATS}, got {image_format!r}")
        self.directory = Path(directory)
        self._durable = durable
        self._images = self.directory / IMAGES
        self._records = self.directory / RECORDS
        self.image_format = image_format
        self._next_index = self._open_or_create(image_format)  # an existing dataset keeps its own image format
        self._ext = self.image_format
        self._encode_params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if self._ext == "jpg" else []
        self._fd: int | None = os.open(self._records, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    @property
    def count(self) -> int:
        """Records in the dataset, including those from earlier sessions."""
        return self._next_index

    def _open_or_create(self, image_format: str) -> int:
        d = self.directory
        if d.exists() and not d.is_dir():
            raise UserError(str(d), "dataset path exists and is not a directory")
        if d.exists() and any(d.iterdir()):
            manifest = _read_own_manifest(d)  # raises UserError for anything that is not our format
            self.image_format = str(manifest.get("image_format", "jpg"))
            self._images.mkdir(exist_ok=True)
            return self._recover_tail()
        d.mkdir(parents=True, exist_ok=True)
        self._images.mkdir(exist_ok=True)
        self.image_format = image_format
        manifest = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "created_unix": time.time(),
            "image_format": image_format,
            "records": RECORDS,
            "images": IMAGES,
            "units": {"steering_duty": "percent", "throttle_duty": "percent", "speed_mps": "m/s", "time_s": "s"},
        }
        write_bytes_atomic(d / MANIFEST, (json.dumps(manifest, indent=2) + "\n").encode(), self._durable)
        return 0

    def _recover_tail(self) -> int:
        """Count acknowledged records; cut an unterminated (never acknowledged) last line so appends start clean."""
        if not self._records.exists():
            return 0
        data = self._records.read_bytes()
        lines, end = _split_complete_lines(data)
        for n, line in enumerate(lines, start=1):
            _parse_line(line, self._records, n)
        if end != len(data):
            os.truncate(self._records, end)
        return len(lines)

    def write(
        self,
        image_bgr: np.ndarray,
        steering_duty: float,
        throttle_duty: float,
        speed_mps: float | None,
        time_s: float,
        **extra: Any,
    ) -> int:
        """Store one frame and its labels; returns its index once it is safely on disk."""
        if self._fd is None:
            raise RuntimeError("DatasetRecorder is closed")
        clash = sorted(set(extra) & set(RESERVED_KEYS))
        if clash:
            raise ValueError(f"extra keys clash with record fields: {clash}")
        values = {"steering_duty": steering_duty, "throttle_duty": throttle_duty, "time_s": time_s}
        for key, value in values.items():
            if not math.isfinite(float(value)):
                raise ValueError(f"{key} must be finite, got {value}")
        ok, buf = cv2.imencode(f".{self._ext}", image_bgr, self._encode_params)
        if not ok:
            raise ValueError(f"could not encode image of shape {getattr(image_bgr, 'shape', None)}")
        index = self._next_index
        name = f"{index:06d}.{self._ext}"
        write_bytes_atomic(self._images / name, buf.tobytes(), self._durable)
        record = {
            "index": index,
            "image": f"{IMAGES}/{name}",
            "steering_duty": float(steering_duty),
            "throttle_duty": float(throttle_duty),
            "speed_mps": None if speed_mps is None else float(speed_mps),
            "time_s": float(time_s),
            **extra,
        }
        line = (json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n").encode()
        os.write(self._fd, line)  # one write on an O_APPEND fd: a kill leaves the whole line or none of it
        if self._durable:
            os.fsync(self._fd)
        self._next_index += 1
        return index

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> DatasetRecorder:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------------------- reading


def _read_own_manifest(directory: Path) -> dict[str, Any]:
    path = directory / MANIFEST
    if not path.is_file():
        raise UserError(str(directory), f"not a dataset: no {MANIFEST} (refusing to write into a non-empty dir)")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(str(path), f"not a {FORMAT_NAME} manifest: {e.msg if hasattr(e, 'msg') else e}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
        raise UserError(str(path), f"not a {FORMAT_NAME} manifest (format key missing or different)")
    if manifest.get("version") != FORMAT_VERSION:
        raise UserError(str(path), f"unsupported {FORMAT_NAME} version {manifest.get('version')!r}")
    return manifest


def _parse_line(line: bytes, path: Path, lineno: int) -> dict[str, Any]:
    try:
        obj = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{path}:{lineno}", f"bad JSON: {e}") from None
    if not isinstance(obj, dict):
        raise UserError(f"{path}:{lineno}", "record is not a JSON object")
    return obj


def _iter_complete_lines(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """(line number, object) for each newline-terminated non-blank line; an unterminated last line is ignored."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise UserError(str(path), f"cannot read: {e.strerror}") from None
    lines, _ = _split_complete_lines(data)
    for n, raw in enumerate(lines, start=1):
        raw = raw.rstrip(b"\r")
        if raw.strip():
            yield n, _parse_line(raw, path, n)


def _optional_number(obj: Mapping[str, Any], key: str, where: str) -> float | None:
    if key not in obj:
        raise UserError(where, f"missing key {key!r}")
    return None if obj[key] is None else _number(obj, key, where)


def _number(obj: Mapping[str, Any], key: str, where: str) -> float:
    if key not in obj:
        raise UserError(where, f"missing key {key!r}")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UserError(where, f"key {key!r} must be a finite number, got {value!r}")
    return float(value)


def _image_path(directory: Path, name: Any, where: str) -> Path:
    if not isinstance(name, str) or not name:
        raise UserError(where, f"image name must be a non-empty string, got {name!r}")
    path = directory / name
    if not path.is_file():
        raise UserError(str(path), f"image file missing (referenced by {where})")
    return path


def detect_format(directory: str | Path) -> str:
    """'deepnncar' or 'tub_v2', from manifest.json."""
    d = Path(directory)
    path = d / MANIFEST
    if not d.is_dir():
        raise UserError(str(d), "dataset directory does not exist")
    if not path.is_file():
        raise UserError(str(d), f"not a dataset: no {MANIFEST}")
    text = path.read_text(errors="replace")
    first = text.split("\n", 1)[0].strip()
    try:
        head = json.loads(first)
    except json.JSONDecodeError:
        head = None
    if isinstance(head, list):  # tub v2: line 1 is the list of inputs
        return "tub_v2"
    _read_own_manifest(d)
    return "deepnncar"


def _read_own(d: Path) -> list[Record]:
    _read_own_manifest(d)
    path = d / RECORDS
    if not path.exists():
        return []
    records = []
    for n, obj in _iter_complete_lines(path):
        where = f"{path}:{n}"
        extra = {k: v for k, v in obj.items() if k not in RESERVED_KEYS}
        records.append(
            Record(
                image_path=_image_path(d, obj.get("image"), where),
                steering_duty=_number(obj, "steering_duty", where),
                throttle_duty=_number(obj, "throttle_duty", where),
                speed_mps=_optional_number(obj, "speed_mps", where),
                time_s=_number(obj, "time_s", where),
                extra=extra,
            )
        )
    return records


def _tub_catalog_meta(d: Path) -> dict[str, Any]:
    path = d / MANIFEST
    lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    if len(lines) < 5:
        raise UserError(str(path), f"tub v2 manifest needs 5 JSON lines, found {len(lines)}")
    try:
        meta = json.loads(lines[4])
    except json.JSONDecodeError as e:
        raise UserError(f"{path}:5", f"bad JSON: {e}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("paths"), list):
        raise UserError(f"{path}:5", "catalog metadata has no 'paths' list")
    return meta


def tub_angle_to_duty(angle: float) -> float:
    """Donkeycar user/angle in [-1, 1] (-1 full left) -> steering duty % in [10, 20]."""
    lo, hi = STEERING_DUTY_RANGE
    a = min(1.0, max(-1.0, angle))
    return (lo + hi) / 2.0 + a * (hi - lo) / 2.0


def tub_throttle_to_duty(throttle: float) -> float:
    """Donkeycar user/throttle in [-1, 1] -> throttle duty % in [15.58, 15.70].

    Forward 0..1 spans the paper's band (0..1 m/s); braking/reverse (< 0) maps to the band's bottom (stopped), since
    the paper's car never reverses.
    """
    lo, hi = THROTTLE_DUTY_RANGE
    t = min(1.0, max(0.0, throttle))
    return lo + t * (hi - lo)


def _read_tub(d: Path) -> list[Record]:
    meta = _tub_catalog_meta(d)
    deleted = set(meta.get("deleted_indexes") or [])
    images = d / IMAGES
    records: list[Record] = []
    for catalog in meta["paths"]:
        path = d / str(catalog)
        if not path.is_file():
            raise UserError(str(path), "catalog file listed in manifest.json is missing")
        for n, obj in _iter_complete_lines(path):
            where = f"{path}:{n}"
            if obj.get("_index") in deleted:
                continue
            for key in TUB_REQUIRED_KEYS:
                if key not in obj:
                    raise UserError(where, f"missing key {key!r}")
            index = obj.get("_index", len(records))
            stamp = obj.get("_timestamp_ms")
            time_s = float(stamp) / 1000.0 if isinstance(stamp, int | float) else float(index) / TUB_DEFAULT_HZ
            extra = {k: v for k, v in obj.items() if k not in TUB_REQUIRED_KEYS}
            extra["source"] = "tub_v2"
            records.append(
                Record(
                    image_path=_image_path(images, obj["cam/image_array"], where),
                    steering_duty=tub_angle_to_duty(_number(obj, "user/angle", where)),
                    throttle_duty=tub_throttle_to_duty(_number(obj, "user/throttle", where)),
                    speed_mps=None,
                    time_s=time_s,
                    extra=extra,
                )
            )
    return records


def read_dataset(directory: str | Path) -> list[Record]:
    """All records of a dataset in either format (detected from manifest.json), in recording order.

    Every referenced image must exist; bad JSON, missing keys or missing images raise UserError naming the file.
    """
    d = Path(directory)
    fmt = detect_format(d)
    return _read_own(d) if fmt == "deepnncar" else _read_tub(d)


def read_image_bytes(record: Record) -> bytes:
    try:
        return record.image_path.read_bytes()
    except OSError as e:
        raise UserError(str(record.image_path), f"cannot read image: {e.strerror}") from None


def decode_image(data: bytes, path: Path) -> np.ndarray:
    """Encoded image bytes -> BGR uint8 (H, W, 3); UserError naming the file if it does not decode."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(str(path), "image file does not decode (corrupt or not an image)")
    return image


def load_image(record: Record) -> np.ndarray:
    return decode_image(read_image_bytes(record), record.image_path)
