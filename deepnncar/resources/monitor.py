"""Resource monitoring (paper, 'Resource Monitoring'): CPU utilisation and temperature samples, and their log.

The samples drive the offload decision at run time, train the temperature forecaster, and feed the plots. The
log is JSON lines, one sample per line, appended and flushed sample by sample, so a crash loses at most the line
being written; `read_samples` ignores such a torn last line.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from deepnncar.errors import UserError

_FIELDS = ("t_s", "cpu_percent", "temperature_c", "offloaded")


@dataclass(frozen=True)
class ResourceSample:
    """One monitoring sample.

    t_s: time of the sample in seconds (any monotonic origin; only differences matter).
    cpu_percent: CPU utilisation in % (0-100) averaged over the interval that ends at t_s.
    temperature_c: the computing unit's temperature in °C at t_s.
    offloaded: whether the RL task ran on a fog device during the interval that ends at t_s.
    """

    t_s: float
    cpu_percent: float
    temperature_c: float
    offloaded: bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(raw: object, where: str) -> ResourceSample:
        """Validate one decoded record; a bad one raises UserError(where, ...)."""
        if not isinstance(raw, dict):
            raise UserError(where, "a sample must be a JSON object")
        missing = [k for k in _FIELDS if k not in raw]
        if missing:
            raise UserError(where, f"sample is missing {', '.join(missing)}")
        extra = sorted(set(raw) - set(_FIELDS))
        if extra:
            raise UserError(where, f"sample has unknown keys {', '.join(extra)}")
        values = {k: _number(raw[k], k, where) for k in ("t_s", "cpu_percent", "temperature_c")}
        if not 0.0 <= values["cpu_percent"] <= 100.0:
            raise UserError(where, f"cpu_percent {values['cpu_percent']} is outside 0-100")
        if not -40.0 <= values["temperature_c"] <= 150.0:
            raise UserError(where, f"temperature_c {values['temperature_c']} is outside -40..150 °C")
        if not isinstance(raw["offloaded"], bool):
            raise UserError(where, "offloaded must be true or false")
        return ResourceSample(offloaded=raw["offloaded"], **values)


def _number(value: object, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise UserError(where, f"{key} must be a finite number, got {value!r}")
    return float(value)


def read_cpu_percent() -> float:
    """System-wide CPU utilisation in % since the previous call (psutil, as in the paper).

    The first call in a process has no previous call to compare with and returns 0.0: call it once at start-up.
    """
    import psutil

    return float(psutil.cpu_percent(interval=None))


class SampleLog:
    """Append samples to a JSON-lines file, flushing each line."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[str] | None = self.path.open("a", encoding="utf-8")

    def append(self, sample: ResourceSample) -> None:
        if self._file is None:
            raise ValueError(f"{self.path}: log is closed")
        self._file.write(json.dumps(sample.to_dict(), allow_nan=False) + "\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> SampleLog:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def read_samples(path: str | Path) -> list[ResourceSample]:
    """All samples of a JSON-lines log, in file order. A torn last line (no newline, not valid JSON) is ignored;
    any other bad line raises UserError naming the file and line."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(str(p), f"cannot read sample log: {e}") from e
    lines = text.split("\n")
    samples = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        is_last_unterminated = number == len(lines)  # after the final "\n" comes only "" for a complete file
        try:
            raw = json.loads(line)
        except json.JSONDecodeError as e:
            if is_last_unterminated:
                break  # torn by a crash mid-write
            raise UserError(f"{p}:{number}", f"not valid JSON ({e.msg})") from e
        samples.append(ResourceSample.from_dict(raw, f"{p}:{number}"))
    return samples


def write_samples(path: str | Path, samples: list[ResourceSample]) -> None:
    """Write a whole log atomically (temp file in the same folder, fsync, replace) — for generated data sets."""
    from deepnncar.atomic import atomic_write

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(p, "".join(json.dumps(s.to_dict(), allow_nan=False) + "\n" for s in samples))
