"""Torch-free forecaster: inference on known weights, save/load, and rejection of bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deepnncar.errors import UserError
from deepnncar.resources.forecaster import (
    Forecaster,
    ForecasterMeta,
    feature_vector,
    history_needed,
    model_paths,
    trend_c_per_min,
)
from deepnncar.resources.monitor import ResourceSample

FEATURES = ("temperature_c", "cpu_percent", "offloaded")


def _linear_model(coef: tuple[float, float, float], bias: float) -> Forecaster:
    """ReLU MLP that computes ΔT = coef·x + bias exactly for inputs where the hidden units stay positive."""
    meta = ForecasterMeta(
        features=FEATURES,
        x_mean=np.zeros(3),
        x_std=np.ones(3),
        y_mean=0.0,
        y_std=1.0,
        horizon_s=30.0,
        sample_period_s=30.0,
    )
    w0 = np.zeros((3, 20))
    w0[:, 0] = coef
    b0 = np.zeros(20)
    b0[0] = 1000.0 + bias  # offset keeps the unit in its linear part
    w1 = np.zeros((20, 40))
    w1[0, 0] = 1.0
    w2 = np.zeros((40, 1))
    w2[0, 0] = 1.0
    b2 = np.array([-1000.0])
    return Forecaster(meta, [(w0, b0), (w1, np.zeros(40)), (w2, b2)])


def _s(t: float, cpu: float, temp: float, off: bool = False) -> ResourceSample:
    return ResourceSample(t_s=t, cpu_percent=cpu, temperature_c=temp, offloaded=off)


def test_predict_adds_the_predicted_change(tmp_path: Path) -> None:
    model = _linear_model((-0.1, 0.05, -2.0), 1.0)
    history = [_s(0, 50, 60.0), _s(30, 80, 61.0)]
    # ΔT = -0.1·61 + 0.05·80 − 2·0 + 1 = −1.1
    assert model.predict(history) == pytest.approx(61.0 - 1.1, abs=1e-9)
    assert model.predict(history, offloaded=True) == pytest.approx(61.0 - 3.1, abs=1e-9)
    model.save(tmp_path / "fc")
    loaded = Forecaster.load(tmp_path / "fc.npz")
    assert loaded.horizon_s == 30.0
    assert loaded.predict(history) == pytest.approx(model.predict(history), abs=1e-3)  # float32 on disk
    with pytest.raises(ValueError):
        model.predict([])


def test_trend_feature() -> None:
    assert trend_c_per_min(_s(0, 0, 50.0), _s(30, 0, 51.0), 75.0) == pytest.approx(2.0)
    assert trend_c_per_min(None, _s(30, 0, 51.0), 75.0) == 0.0
    assert trend_c_per_min(_s(0, 0, 50.0), _s(300, 0, 51.0), 75.0) == 0.0  # a gap: no trend


def test_past_temperature_and_switch_features() -> None:
    feats = ("temp_change_1", "temp_change_2", "temp_change_3", "cpu_change", "offload_switch")
    history = [_s(0, 30, 66.1), _s(30, 35, 66.6), _s(60, 50, 67.1), _s(90, 40, 66.6, off=True)]
    x = feature_vector(feats, history, offloaded=False, max_gap_s=75.0)
    assert x == pytest.approx([-0.5, 0.0, 0.5, -10.0, -1.0])
    x = feature_vector(feats, history[-2:], offloaded=True, max_gap_s=75.0)
    assert x == pytest.approx([-0.5, 0.0, 0.0, -10.0, 0.0])  # lags the history lacks count as no change
    gap = [_s(0, 30, 60.0), _s(300, 35, 66.6), _s(330, 50, 67.1)]
    assert feature_vector(feats, gap, False, 75.0) == pytest.approx([0.5, 0.0, 0.0, 15.0, 0.0])  # not across a gap
    assert history_needed(feats) == 4 and history_needed(("temperature_c", "offloaded")) == 1
    assert history_needed(("temperature_c", "trend_c_per_min")) == 2


def test_clipped_inputs_and_snapped_output() -> None:
    feats = ("temp_change_1",)
    meta = ForecasterMeta(
        features=feats,
        x_mean=np.zeros(1),
        x_std=np.ones(1),
        y_mean=0.0,
        y_std=1.0,
        horizon_s=30.0,
        sample_period_s=30.0,
        output_step_c=0.5,
        change_clip_c=0.6,
    )
    identity = [(np.ones((1, 1)), np.zeros(1))]  # ΔT = temp_change_1, i.e. the last change goes on
    model = Forecaster(meta, identity)
    assert model.predict_delta(np.array([[0.4], [0.7], [3.0], [-3.0]])) == pytest.approx([0.5, 0.5, 0.5, -0.5])
    assert model.history_len == 2
    assert model.predict([_s(0, 30, 60.0), _s(30, 30, 63.0)]) == pytest.approx(63.5)
    raw = Forecaster(ForecasterMeta(**{**meta.__dict__, "output_step_c": 0.0, "change_clip_c": 0.0}), identity)
    assert raw.predict_delta(np.array([[0.4], [3.0]])) == pytest.approx([0.4, 3.0])


def test_model_paths() -> None:
    for p in ("m/fc", "m/fc.npz", "m/fc.json"):
        assert model_paths(p) == (Path("m/fc.npz"), Path("m/fc.json"))


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    stem = tmp_path / "fc"
    _linear_model((0.0, 0.0, 0.0), 0.0).save(stem)
    return stem


def _edit_meta(stem: Path, **changes: object) -> None:
    path = stem.with_suffix(".json")
    raw = json.loads(path.read_text())
    raw.update(changes)
    path.write_text(json.dumps(raw))


@pytest.mark.parametrize(
    ("changes", "problem"),
    [
        ({"format": "something"}, "not a forecaster"),
        ({"version": 9}, "unsupported version"),
        ({"features": ["temperature_c", "bogus", "offloaded"]}, "features"),
        ({"x_mean": [0.0, 0.0]}, "x_mean"),
        ({"x_std": [1.0, 0.0, 1.0]}, "x_std"),
        ({"horizon_s": -1}, "horizon_s"),
        ({"y_std": "wide"}, "y_std"),
        ({"activation": "sigmoid"}, "activation"),
        ({"output_step_c": -0.5}, "output_step_c"),
        ({"change_clip_c": "big"}, "change_clip_c"),
    ],
)
def test_bad_metadata(saved: Path, changes: dict[str, object], problem: str) -> None:
    _edit_meta(saved, **changes)
    with pytest.raises(UserError) as e:
        Forecaster.load(saved)
    assert e.value.where.endswith("fc.json")
    assert problem in e.value.problem


def test_missing_or_garbled_files(saved: Path) -> None:
    saved.with_suffix(".json").write_text("{not json")
    with pytest.raises(UserError, match="cannot read forecaster metadata"):
        Forecaster.load(saved)
    saved.with_suffix(".json").unlink()
    with pytest.raises(UserError, match="not found"):
        Forecaster.load(saved)


def test_bad_weights(saved: Path) -> None:
    npz = saved.with_suffix(".npz")
    good = dict(np.load(npz, allow_pickle=False))

    def write(arrays: dict[str, np.ndarray]) -> None:
        with npz.open("wb") as f:
            np.savez(f, **arrays)

    write({**good, "w1": np.zeros((7, 40))})
    with pytest.raises(UserError, match="do not fit"):
        Forecaster.load(saved)
    bad = good["w0"].copy()
    bad[0, 0] = np.nan
    write({**good, "w0": bad})
    with pytest.raises(UserError, match="non-finite"):
        Forecaster.load(saved)
    write({**good, "extra": np.zeros(2)})
    with pytest.raises(UserError, match="nothing else"):
        Forecaster.load(saved)
    write({**good, "w2": np.zeros((40, 2)), "b2": np.zeros(2)})
    with pytest.raises(UserError, match="1 output"):
        Forecaster.load(saved)
    write({**good, "w0": np.array([{"evil": 1}], dtype=object)})  # needs pickle to load: refused
    with pytest.raises(UserError, match="cannot read forecaster weights"):
        Forecaster.load(saved)
    npz.write_bytes(b"garbage")
    with pytest.raises(UserError, match="cannot read forecaster weights"):
        Forecaster.load(saved)
    npz.unlink()
    with pytest.raises(UserError, match="not found"):
        Forecaster.load(saved)
