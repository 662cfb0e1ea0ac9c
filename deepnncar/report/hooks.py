"""Data the report does not produce itself, read from files (validated; a bad file is one UserError line).

- `load_up_reports(paths)`: `deepnncar up --report FILE` JSON files of real multi-process runs -> T_R per strategy.
  A file gives its strategy ("strategy") and T_R either as raw samples ("pipeline_time_ms_samples": [ms, ...],
  drawn as a box) or, as `up` writes today, as percentiles ("cycle_ms": {"p50": ms, "p99": ms}, drawn as marks).
- `load_forecast(path)`: forecast vs actual temperature; CSV with a header or JSON lines; columns `actual_c`,
  `predicted_c`, optional `t_s`.
- `load_monitor_log(path)`: the resource monitor's JSON-lines log (deepnncar.resources.monitor) -> temperature and
  offload state over time.
- `load_offload_runs(path)`: per-cycle rows of dw runs; CSV or JSON lines; columns `offloaded` (true/false or 1/0),
  `speed_mps`, `pipeline_time_ms` (either of the last two may be empty).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from deepnncar.errors import UserError


def _read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows of a CSV file (with header) or a JSON-lines file, as dicts."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(str(path), f"cannot read: {exc}") from None
    if path.suffix.lower() == ".csv":
        return [dict(r) for r in csv.DictReader(text.splitlines())]
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise UserError(f"{path}:{number}", f"not valid JSON ({exc.msg})") from None
        if not isinstance(row, dict):
            raise UserError(f"{path}:{number}", "each line must be a JSON object")
        rows.append(row)
    return rows


def _number(value: Any, where: str, key: str, optional: bool = False) -> float:
    if optional and (value is None or value == ""):
        return math.nan
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise UserError(where, f"{key} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise UserError(where, f"{key} must be finite, got {value!r}")
    return x


def _flag(value: Any, where: str, key: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise UserError(where, f"{key} must be true/false or 1/0, got {value!r}")


def _columns(path: Path, rows: list[dict[str, Any]], required: Sequence[str]) -> None:
    if not rows:
        raise UserError(str(path), "no rows")
    missing = [k for k in required if k not in rows[0]]
    if missing:
        raise UserError(str(path), f"missing column {', '.join(missing)}")


def load_forecast(path: Path) -> dict[str, np.ndarray]:
    rows = _read_rows(path)
    _columns(path, rows, ("actual_c", "predicted_c"))
    actual = np.array([_number(r["actual_c"], f"{path}:{i + 1}", "actual_c") for i, r in enumerate(rows)])
    predicted = np.array([_number(r["predicted_c"], f"{path}:{i + 1}", "predicted_c") for i, r in enumerate(rows)])
    if np.any(actual == 0):
        raise UserError(str(path), "actual_c of 0 °C makes the percentage error undefined")
    t = np.array([_number(r.get("t_s", i), f"{path}:{i + 1}", "t_s") for i, r in enumerate(rows)])
    return {"t_s": t, "actual_c": actual, "predicted_c": predicted}


def mape_percent(actual: np.ndarray, predicted: np.ndarray) -> float:
    """Mean absolute percentage error (the paper's metric for the forecaster), %."""
    return float(np.mean(np.abs(predicted - actual) / np.abs(actual)) * 100.0)


def load_monitor_log(path: Path) -> dict[str, np.ndarray]:
    from deepnncar.resources.monitor import read_samples

    samples = read_samples(path)
    if not samples:
        raise UserError(str(path), "no samples")
    return {
        "t_s": np.array([s.t_s for s in samples]),
        "temperature_c": np.array([s.temperature_c for s in samples]),
        "offloaded": np.array([s.offloaded for s in samples], dtype=bool),
    }


def load_offload_runs(path: Path) -> dict[str, dict[str, list[float]]]:
    """{"onboard"|"offloaded": {"speed_mps": [...], "pipeline_time_ms": [...]}}; empty cells are skipped."""
    rows = _read_rows(path)
    _columns(path, rows, ("offloaded",))
    out: dict[str, dict[str, list[float]]] = {
        k: {"speed_mps": [], "pipeline_time_ms": []} for k in ("onboard", "offloaded")
    }
    for i, r in enumerate(rows):
        where = f"{path}:{i + 1}"
        state = "offloaded" if _flag(r["offloaded"], where, "offloaded") else "onboard"
        for key in ("speed_mps", "pipeline_time_ms"):
            x = _number(r.get(key), where, key, optional=True)
            if not math.isnan(x):
                out[state][key].append(x)
    return out


def load_up_reports(paths: Sequence[Path]) -> dict[str, dict[str, Any]]:
    """T_R per strategy from `up --report` files: {"samples": [ms...], "p50": [..], "p99": [..], "files": [...]}."""
    out: dict[str, dict[str, Any]] = {}
    for path in paths:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UserError(str(path), "no such file") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UserError(str(path), f"not a readable JSON report ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("strategy"), str):
            raise UserError(str(path), "not an `up --report` file (no strategy)")
        entry = out.setdefault(data["strategy"], {"samples": [], "p50": [], "p99": [], "files": []})
        entry["files"].append(str(path))
        samples = data.get("pipeline_time_ms_samples")
        if samples is not None:
            if not isinstance(samples, list):
                raise UserError(str(path), "pipeline_time_ms_samples must be a list of ms")
            entry["samples"].extend(_number(x, str(path), "pipeline_time_ms_samples") for x in samples)
        cycle = data.get("cycle_ms")
        if isinstance(cycle, dict):
            for key in ("p50", "p99"):
                if cycle.get(key) is not None:
                    entry[key].append(_number(cycle[key], str(path), f"cycle_ms.{key}"))
        if samples is None and not entry["p50"]:
            raise UserError(str(path), "has neither pipeline_time_ms_samples nor cycle_ms.p50")
    return out
