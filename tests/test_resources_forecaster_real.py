"""The shipped forecaster on the real Pi 3's log (data/real-car/rpi3-thermal.csv): it must beat persistence ("the
next reading equals the last one") on the held-out last 30 % of the file, the rows it was not trained on."""

from __future__ import annotations

import numpy as np
import pytest

from deepnncar.lab.forecaster_train import evaluate, mape_percent, read_authors_log, split_train_test
from deepnncar.paths import models_dir, project_root
from deepnncar.resources.forecaster import Forecaster

REAL_LOG = project_root() / "data" / "real-car" / "rpi3-thermal.csv"


@pytest.fixture(scope="module")
def shipped() -> Forecaster:
    return Forecaster.load(models_dir() / "forecaster")


def test_shipped_forecaster_beats_persistence_on_the_held_out_rows(shipped: Forecaster) -> None:
    samples = read_authors_log(REAL_LOG, shipped.meta.sample_period_s)
    train, test = split_train_test(
        [samples], None, 0.3, shipped.horizon_s, shipped.meta.sample_period_s, shipped.meta.features
    )
    assert len(test) == 535 and train.t_s.max() < (test.t_s - shipped.horizon_s).min()
    report = evaluate(shipped, test)
    assert report.persistence_mape_percent == pytest.approx(0.6955, abs=1e-3)
    assert report.mape_percent < report.persistence_mape_percent
    # the model's metadata quotes these very rows (it was trained on the first 70 % of this file)
    assert shipped.meta.metrics["mape_percent"] == pytest.approx(report.mape_percent, abs=1e-5)
    assert shipped.meta.metrics["n_test"] == report.n_test
    assert "rpi3-thermal.csv" in shipped.meta.trained_on


def test_rm_history_gives_the_same_forecast_as_the_data_set(shipped: Forecaster) -> None:
    """The RM keeps the last `history_len` samples and calls predict(); that must equal the batch path."""
    samples = read_authors_log(REAL_LOG, shipped.meta.sample_period_s)
    _, test = split_train_test(
        [samples], None, 0.3, shipped.horizon_s, shipped.meta.sample_period_s, shipped.meta.features
    )
    batch = test.temperature_c + shipped.predict_delta(test.x)
    first = len(samples) - len(test) - 1  # the input row of the first held-out pair
    one_by_one = []
    for i in range(first, len(samples) - 1):
        history = samples[max(0, i + 1 - shipped.history_len) : i + 1]
        one_by_one.append(shipped.predict(history, offloaded=samples[i + 1].offloaded))
    assert np.allclose(one_by_one, batch)


def test_persistence_on_the_whole_file() -> None:
    temps = np.array([s.temperature_c for s in read_authors_log(REAL_LOG)])
    assert mape_percent(temps[1:], temps[:-1]) == pytest.approx(0.577, abs=1e-3)  # the figure docs/ quote
