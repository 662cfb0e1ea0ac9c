"""Temperature forecaster, torch-free inference (paper, 'Temperature Forecasting').

The paper's 2-layer MLP (20 and 40 neurons) forecasts the RPi3 temperature 30 s ahead from the current temperature
and CPU utilisation. Inputs are named in the model's metadata and computed by `feature_vector`; the default set is
- temperature_c: the current temperature (paper);
- cpu_percent: CPU utilisation over the last monitoring interval (paper);
- offloaded: whether the RL task runs on a fog device during the forecast window. The paper logged it with the
  data set; offloading removes load, so it changes where the temperature goes next, which the last interval's
  cpu_percent cannot show yet. It earns its place at offload transitions (docs/resource-manager.md has the
  figures). By default the current state is assumed to persist (the last sample's flag); the caller can ask
  "what if" with `offloaded=`.
Optional, chosen by ablation on the real Pi's log (docs/resource-manager.md has the table):
- temp_change_K (K = 1..4): T(t) − T(t − K periods), the past temperatures. The real sensor reads in 0.54 °C
  steps and its reading flickers between neighbouring steps; the recent steps tell a flicker (likely to come back)
  from a move;
- cpu_change: CPU % now minus one period before;
- offload_switch: the offload state of the forecast window minus the last sample's (+1 going out, −1 coming back);
- trend_c_per_min, the slope between the last two samples (same information as temp_change_1, per minute).
The model may snap its forecast to the sensor's grid (`output_step_c`, the forecast is then a reading the sensor
can give).
The network predicts the change ΔT over the horizon (not T itself): ΔT is small and centred, so the MLP spends its
capacity on the dynamics instead of reproducing the 40-80 °C offset.

Files: `<stem>.npz` (weights, read with allow_pickle=False) + `<stem>.json` (feature names and normalisation,
horizon, sample period, held-out MAPE). A bad pair raises UserError naming the file.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deepnncar.errors import UserError
from deepnncar.resources.monitor import ResourceSample

FORMAT = "deepnncar-temperature-forecaster"
VERSION = 1
MAX_LAG = 4
TEMP_CHANGES = tuple(f"temp_change_{k}" for k in range(1, MAX_LAG + 1))
KNOWN_FEATURES = (
    "temperature_c",
    "cpu_percent",
    "trend_c_per_min",
    "offloaded",
    *TEMP_CHANGES,
    "cpu_change",
    "offload_switch",
)
DEFAULT_FEATURES = ("temperature_c", "cpu_percent", "offloaded")
ACTIVATIONS = ("relu", "tanh")


def model_paths(path: str | Path) -> tuple[Path, Path]:
    """(<stem>.npz, <stem>.json) for a stem or for either file's path."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".npz", ".json") else p
    return stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")


def trend_c_per_min(prev: ResourceSample | None, cur: ResourceSample, max_gap_s: float) -> float:
    """Temperature slope between two samples in °C/min; 0 without a usable previous sample."""
    if prev is None:
        return 0.0
    dt = cur.t_s - prev.t_s
    if not 0.0 < dt <= max_gap_s:
        return 0.0
    return (cur.temperature_c - prev.temperature_c) / dt * 60.0


def history_needed(features: Sequence[str]) -> int:
    """How many samples (the last one included) the features look at."""
    lags = [int(f.rsplit("_", 1)[1]) for f in features if f in TEMP_CHANGES]
    back = max([*lags, 1 if {"trend_c_per_min", "cpu_change"} & set(features) else 0])
    return back + 1


def _lagged(history: Sequence[ResourceSample], k: int, max_gap_s: float) -> ResourceSample | None:
    """The sample k periods before the last one, if the history has it without a gap."""
    if len(history) <= k:
        return None
    window = history[-1 - k :]
    if any(not 0.0 < b.t_s - a.t_s <= max_gap_s for a, b in itertools.pairwise(window)):
        return None
    return window[0]


def feature_vector(
    features: Sequence[str], history: Sequence[ResourceSample], offloaded: bool, max_gap_s: float
) -> np.ndarray:
    """The model inputs, in the order of `features`, before normalisation; history is oldest first. A lag the
    history lacks (start, or a gap) counts as no change."""
    cur = history[-1]
    prev = _lagged(history, 1, max_gap_s)
    values = {
        "temperature_c": cur.temperature_c,
        "cpu_percent": cur.cpu_percent,
        "trend_c_per_min": trend_c_per_min(prev, cur, max_gap_s),
        "offloaded": 1.0 if offloaded else 0.0,
        "cpu_change": cur.cpu_percent - prev.cpu_percent if prev is not None else 0.0,
        "offload_switch": float(offloaded) - float(cur.offloaded),
    }
    for k, name in enumerate(TEMP_CHANGES, start=1):
        if name in features:
            old = _lagged(history, k, max_gap_s)
            values[name] = cur.temperature_c - old.temperature_c if old is not None else 0.0
    return np.array([values[f] for f in features], dtype=np.float64)


@dataclass(frozen=True)
class ForecasterMeta:
    features: tuple[str, ...]
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: float
    y_std: float
    horizon_s: float
    sample_period_s: float
    activation: str = "relu"
    output_step_c: float = 0.0  # > 0: the forecast is snapped to the sensor's grid, T(t) + k·step
    change_clip_c: float = 0.0  # > 0: temp_change_K inputs are clipped to ±this (a flicker, not the size of a swing)
    metrics: dict[str, Any] = field(default_factory=dict)
    trained_on: str = ""

    @property
    def max_gap_s(self) -> float:
        """The previous sample counts for the trend only if it is at most this old (2.5 periods: one missed tick)."""
        return 2.5 * self.sample_period_s

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "features": list(self.features),
            "x_mean": [float(v) for v in self.x_mean],
            "x_std": [float(v) for v in self.x_std],
            "y_mean": float(self.y_mean),
            "y_std": float(self.y_std),
            "horizon_s": float(self.horizon_s),
            "sample_period_s": float(self.sample_period_s),
            "activation": self.activation,
            "output_step_c": float(self.output_step_c),
            "change_clip_c": float(self.change_clip_c),
            "target": "temperature change over horizon_s, °C",
            "metrics": self.metrics,
            "trained_on": self.trained_on,
        }


class Forecaster:
    """Predict the temperature `horizon_s` ahead from recent samples (numpy only)."""

    def __init__(self, meta: ForecasterMeta, weights: list[tuple[np.ndarray, np.ndarray]]) -> None:
        self.meta = meta
        self._layers = [(np.asarray(w, np.float64), np.asarray(b, np.float64)) for w, b in weights]

    @property
    def horizon_s(self) -> float:
        return self.meta.horizon_s

    @property
    def history_len(self) -> int:
        """How many recent samples `predict` needs (the callers keep at least this many)."""
        return history_needed(self.meta.features)

    @classmethod
    def load(cls, path: str | Path) -> Forecaster:
        npz_path, json_path = model_paths(path)
        meta = _load_meta(json_path)
        weights = _load_weights(npz_path)
        _check_shapes(npz_path, weights, len(meta.features))
        return cls(meta, weights)

    def save(self, path: str | Path) -> None:
        """Write <stem>.npz and <stem>.json atomically."""
        npz_path, json_path = model_paths(path)
        arrays = {}
        for i, (w, b) in enumerate(self._layers):
            arrays[f"w{i}"] = w.astype(np.float32)
            arrays[f"b{i}"] = b.astype(np.float32)
        _atomic_write(npz_path, lambda f: np.savez(f, allow_pickle=False, **arrays))
        text = json.dumps(self.meta.to_json(), indent=2, allow_nan=False) + "\n"
        _atomic_write(json_path, lambda f: f.write(text.encode("utf-8")))

    def predict(self, history: Sequence[ResourceSample], offloaded: bool | None = None) -> float:
        """Temperature in °C `horizon_s` after the last sample of `history` (oldest first, ≥ 1 sample).

        offloaded: the offload state during the forecast window; default the last sample's state (no change)."""
        if not history:
            raise ValueError("predict needs at least one sample")
        cur = history[-1]
        state = cur.offloaded if offloaded is None else offloaded
        x = feature_vector(self.meta.features, history, state, self.meta.max_gap_s)
        return float(cur.temperature_c + self.predict_delta(x[None, :])[0])

    def predict_delta(self, x: np.ndarray) -> np.ndarray:
        """Predicted temperature change (°C) for raw feature rows x of shape (n, n_features)."""
        h = (clip_changes(x, self.meta.features, self.meta.change_clip_c) - self.meta.x_mean) / self.meta.x_std
        act = np.tanh if self.meta.activation == "tanh" else (lambda v: np.maximum(v, 0.0))
        for i, (w, b) in enumerate(self._layers):
            h = h @ w + b
            if i < len(self._layers) - 1:
                h = act(h)
        delta = h[:, 0] * self.meta.y_std + self.meta.y_mean
        step = self.meta.output_step_c
        return np.round(delta / step) * step if step > 0 else delta


def clip_changes(x: np.ndarray, features: Sequence[str], clip_c: float) -> np.ndarray:
    """x with its temp_change_K columns clipped to ±clip_c (0 = unchanged)."""
    x = np.array(x, dtype=np.float64)
    if clip_c > 0:
        cols = [i for i, f in enumerate(features) if f in TEMP_CHANGES]
        x[:, cols] = np.clip(x[:, cols], -clip_c, clip_c)
    return x


def _atomic_write(path: Path, write: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes it 0600; shipped files must be readable by the car's user
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _load_meta(path: Path) -> ForecasterMeta:
    where = str(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise UserError(where, "forecaster metadata not found (train one with `deepnncar train-forecaster`)") from e
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(where, f"cannot read forecaster metadata: {e}") from e
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise UserError(where, f"not a forecaster metadata file (format must be {FORMAT!r})")
    if raw.get("version") != VERSION:
        raise UserError(where, f"unsupported version {raw.get('version')!r} (expected {VERSION})")
    features = raw.get("features")
    if (
        not isinstance(features, list)
        or not features
        or len(set(features)) != len(features)
        or any(f not in KNOWN_FEATURES for f in features)
    ):
        raise UserError(where, f"features must be a list of distinct names from {list(KNOWN_FEATURES)}")
    x_mean = _vector(raw, "x_mean", len(features), where)
    x_std = _vector(raw, "x_std", len(features), where)
    if np.any(x_std <= 0):
        raise UserError(where, "x_std must be > 0")
    y_mean, y_std = _scalar(raw, "y_mean", where), _scalar(raw, "y_std", where)
    horizon, period = _scalar(raw, "horizon_s", where), _scalar(raw, "sample_period_s", where)
    if y_std <= 0 or horizon <= 0 or period <= 0:
        raise UserError(where, "y_std, horizon_s and sample_period_s must be > 0")
    activation = raw.get("activation", "relu")
    if activation not in ACTIVATIONS:
        raise UserError(where, f"activation must be one of {list(ACTIVATIONS)}")
    step = raw.get("output_step_c", 0.0)
    if isinstance(step, bool) or not isinstance(step, int | float) or not 0.0 <= step <= 5.0:
        raise UserError(where, "output_step_c must be a number in 0..5 °C")
    clip = raw.get("change_clip_c", 0.0)
    if isinstance(clip, bool) or not isinstance(clip, int | float) or not 0.0 <= clip <= 50.0:
        raise UserError(where, "change_clip_c must be a number in 0..50 °C")
    metrics = raw.get("metrics", {})
    return ForecasterMeta(
        features=tuple(features),
        x_mean=x_mean,
        x_std=x_std,
        y_mean=y_mean,
        y_std=y_std,
        horizon_s=horizon,
        sample_period_s=period,
        activation=activation,
        output_step_c=float(step),
        change_clip_c=float(clip),
        metrics=metrics if isinstance(metrics, dict) else {},
        trained_on=str(raw.get("trained_on", "")),
    )


def _scalar(raw: dict[str, Any], key: str, where: str) -> float:
    v = raw.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise UserError(where, f"{key} must be a finite number")
    return float(v)


def _vector(raw: dict[str, Any], key: str, n: int, where: str) -> np.ndarray:
    v = raw.get(key)
    if (
        not isinstance(v, list)
        or len(v) != n
        or any(isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) for x in v)
    ):
        raise UserError(where, f"{key} must be a list of {n} finite numbers")
    return np.array(v, dtype=np.float64)


def _load_weights(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.array(data[k]) for k in data.files}
    except FileNotFoundError as e:
        raise UserError(where, "forecaster weights not found (train one with `deepnncar train-forecaster`)") from e
    except (OSError, ValueError, EOFError) as e:
        raise UserError(where, f"cannot read forecaster weights: {e}") from e
    layers = []
    i = 0
    while f"w{i}" in arrays and f"b{i}" in arrays:
        layers.append((arrays[f"w{i}"], arrays[f"b{i}"]))
        i += 1
    if not layers or len(arrays) != 2 * len(layers):
        raise UserError(where, "weights must be arrays w0, b0, w1, b1, ... and nothing else")
    return layers


def _check_shapes(path: Path, layers: list[tuple[np.ndarray, np.ndarray]], n_in: int) -> None:
    width = n_in
    for i, (w, b) in enumerate(layers):
        if w.dtype.kind != "f" or b.dtype.kind != "f":
            raise UserError(str(path), f"w{i}/b{i} must be floating point")
        if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
            raise UserError(str(path), f"w{i} {w.shape} / b{i} {b.shape} do not fit an input of width {width}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise UserError(str(path), f"w{i}/b{i} contain non-finite values")
        width = w.shape[1]
    if width != 1:
        raise UserError(str(path), f"the last layer must have 1 output, has {width}")
