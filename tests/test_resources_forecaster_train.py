"""Simulated thermal logs, the data set built from them, and a tiny training run (torch)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deepnncar.errors import UserError
from deepnncar.lab.forecaster_train import (
    POST_SWITCH_ROWS,
    build_dataset,
    mape_percent,
    read_authors_log,
    sample_period_s,
    simulate_thermal_log,
    split_train_test,
)
from deepnncar.resources.monitor import ResourceSample
from deepnncar.sim.thermal import ThermalParams, quantise_reading

REAL_LOG = Path(__file__).resolve().parent.parent / "data" / "real-car" / "rpi3-thermal.csv"


def test_simulated_log_is_deterministic_and_plausible() -> None:
    a = simulate_thermal_log(2.0, seed=3)
    b = simulate_thermal_log(2.0, seed=3)
    assert a == b
    assert a != simulate_thermal_log(2.0, seed=4)
    assert len(a) == 240
    assert sample_period_s(a) == pytest.approx(30.0)
    temps = np.array([s.temperature_c for s in a])
    p = ThermalParams()
    assert temps.min() > 39.0 and temps.max() < p.steady_state_c(1.0) + 1.0  # starts at 40-60 °C
    assert any(s.offloaded for s in a) and not all(s.offloaded for s in a)


def test_offloading_lowers_the_load() -> None:
    samples = simulate_thermal_log(6.0, seed=0)
    cpu_on = np.mean([s.cpu_percent for s in samples if s.offloaded])
    hot_onboard = [s.cpu_percent for s in samples if not s.offloaded and s.temperature_c > 68.0]
    assert cpu_on < np.mean(hot_onboard)


def test_build_dataset_pairs_samples_one_horizon_apart() -> None:
    samples = [
        ResourceSample(t_s=30.0 * k, cpu_percent=50.0, temperature_c=50.0 + k, offloaded=k >= 3) for k in range(6)
    ]
    del samples[4]  # a missed tick: sample 3 has no partner 30 s later
    ds = build_dataset(samples, horizon_s=30.0, period_s=30.0, features=("temperature_c", "offloaded"))
    assert list(ds.temperature_c) == [50.0, 51.0, 52.0]
    assert np.allclose(ds.delta_c, 1.0)
    assert list(ds.offloaded) == [False, False, True]  # the state in the window after t
    assert list(ds.switched) == [False, False, True]
    assert mape_percent(ds.actual_c, ds.actual_c) == 0.0


def test_simulated_readings_can_be_quantised() -> None:
    samples = simulate_thermal_log(1.0, seed=2, sensor_step_c=0.538)
    assert all(s.temperature_c == pytest.approx(quantise_reading(s.temperature_c, 0.538)) for s in samples)


def test_authors_log_is_read_as_samples_one_period_apart() -> None:
    samples = read_authors_log(REAL_LOG, period_s=30.0)
    assert len(samples) == 1788
    assert samples[0] == ResourceSample(t_s=30.0, cpu_percent=2.7, temperature_c=55.8, offloaded=False)
    assert sample_period_s(samples) == 30.0
    assert sum(s.offloaded for s in samples) == 142


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("Seq,Temperature,CPU,Offloading\n1,50,10,0\n", "columns must be"),
        ("Sequence,Temperature,CPU,Offloading\n1,50,ten,0\n", "not a number"),
        ("Sequence,Temperature,CPU,Offloading\n1,50,10,2\n", "Offloading must be 0 or 1"),
        ("Sequence,Temperature,CPU,Offloading\n1,50,170,0\n", "outside 0-100"),
        ("Sequence,Temperature,CPU,Offloading\n2,50,10,0\n1,50,10,0\n", "must increase"),
    ],
)
def test_bad_authors_log(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "log.csv"
    path.write_text(text)
    with pytest.raises(UserError) as e:
        read_authors_log(path)
    assert problem in e.value.problem and str(path) in e.value.where


def test_holdout_is_the_end_of_the_file_in_time_order() -> None:
    samples = read_authors_log(REAL_LOG)
    feats = ("temp_change_1", "temp_change_2", "offloaded")
    train, test = split_train_test([samples], None, 0.3, 30.0, 30.0, feats)
    t_cut = samples[round(0.7 * len(samples))].t_s
    assert train.t_s.max() < t_cut <= (test.t_s - 30.0).min()  # no training target inside the held-out part
    assert len(train) + len(test) == len(samples) - 2  # every pair once, but the one across the cut
    assert len(test) == len(samples) - round(0.7 * len(samples)) - 1
    assert int(test.switched.sum()) == 26 and int(train.switched.sum()) == 0  # all offload switches are held out
    after = test.since_switch <= POST_SWITCH_ROWS
    assert 100 < int(after.sum()) < 26 * POST_SWITCH_ROWS  # switches close together share rows


def test_since_switch_counts_rows_from_the_switch() -> None:
    samples = [ResourceSample(t_s=30.0 * k, cpu_percent=50.0, temperature_c=60.0, offloaded=k >= 3) for k in range(8)]
    ds = build_dataset(samples, horizon_s=30.0, period_s=30.0, features=("offloaded",))
    # targets are rows 1..7; the switch is at row 3 (its first offloaded row)
    assert list(ds.since_switch) == [np.inf, np.inf, 1, 2, 3, 4, 5]


@pytest.mark.train
def test_tiny_train_exports_a_torch_free_model(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from deepnncar.lab.forecaster_train import plot_predictions, train_forecaster

    samples = simulate_thermal_log(3.0, seed=1)
    model, report, test = train_forecaster([samples], epochs=15, seed=0)
    assert np.isfinite(report.mape_percent) and report.n_test > 50
    assert report.mape_percent < 5.0
    stem = tmp_path / "fc"
    model.save(stem)
    plot_predictions(tmp_path / "fc.png", model, test, report)
    assert (tmp_path / "fc.png").stat().st_size > 1000
    expected = model.predict(samples[-2:])
    code = (
        "import sys; sys.modules['torch'] = None\n"  # any torch import now fails
        "from deepnncar.resources.forecaster import Forecaster\n"
        "from deepnncar.resources.monitor import ResourceSample\n"
        f"m = Forecaster.load({str(stem)!r})\n"
        f"h = [ResourceSample(**d) for d in {[s.to_dict() for s in samples[-2:]]!r}]\n"
        "print(m.predict(h), m.meta.metrics['mape_percent'])\n"
    )
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
    )
    predicted, mape = (float(v) for v in out.stdout.split())
    assert predicted == pytest.approx(expected, abs=1e-3)
    assert mape == pytest.approx(report.mape_percent, abs=1e-5)


def _cli(argv: list[str]) -> int:
    import argparse

    from deepnncar.commands import train_forecaster

    parser = argparse.ArgumentParser(prog="deepnncar")
    train_forecaster.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


@pytest.mark.train
def test_train_forecaster_command(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from deepnncar.errors import UserError
    from deepnncar.resources.forecaster import Forecaster

    out = tmp_path / "models" / "fc"
    code = _cli(
        [
            "train-forecaster",
            "--data",
            str(tmp_path / "sim.jsonl"),
            "--simulate",
            "1.5",
            "--epochs",
            "3",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    model = Forecaster.load(out)
    assert model.meta.metrics["n_test"] > 0
    assert "simulate_thermal_log(1.5 h, seed 0" in model.meta.trained_on
    assert (tmp_path / "models" / "fc.png").exists()
    with pytest.raises(UserError, match="no such file"):
        _cli(["train-forecaster", "--data", str(tmp_path / "missing.jsonl"), "--out", str(out)])
    with pytest.raises(UserError, match="exactly one log file"):
        _cli(
            [
                "train-forecaster",
                "--data",
                str(tmp_path / "a.jsonl"),
                str(tmp_path / "b.jsonl"),
                "--simulate",
                "1",
                "--out",
                str(out),
            ]
        )
