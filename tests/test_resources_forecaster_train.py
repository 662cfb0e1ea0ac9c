"""Simulated thermal logs, the data set built from them, and a tiny training run (torch)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deepnncar.resources.forecaster_train import build_dataset, mape_percent, sample_period_s, simulate_thermal_log
from deepnncar.resources.monitor import ResourceSample


def test_simulated_log_is_deterministic_and_plausible() -> None:
    a = simulate_thermal_log(2.0, seed=3)
    b = simulate_thermal_log(2.0, seed=3)
    assert a == b
    assert a != simulate_thermal_log(2.0, seed=4)
    assert len(a) == 240
    assert sample_period_s(a) == pytest.approx(30.0)
    temps = np.array([s.temperature_c for s in a])
    assert temps.min() > 40.0 and temps.max() < 85.0  # between the Pi 3's idle and full-load steady states
    assert any(s.offloaded for s in a) and not all(s.offloaded for s in a)


def test_offloading_lowers_the_load() -> None:
    samples = simulate_thermal_log(6.0, seed=0)
    cpu_on = np.mean([s.cpu_percent for s in samples if s.offloaded])
    hot_onboard = [s.cpu_percent for s in samples if not s.offloaded and s.temperature_c > 68.0]
    assert cpu_on < np.mean(hot_onboard)


def test_build_dataset_pairs_samples_one_horizon_apart() -> None:
    samples = [ResourceSample(t_s=30.0 * k, cpu_percent=50.0, temperature_c=50.0 + k, offloaded=k >= 3)
               for k in range(6)]
    del samples[4]  # a missed tick: sample 3 has no partner 30 s later
    ds = build_dataset(samples, horizon_s=30.0, period_s=30.0, features=("temperature_c", "offloaded"))
    assert list(ds.temperature_c) == [50.0, 51.0, 52.0]
    assert np.allclose(ds.delta_c, 1.0)
    assert list(ds.offloaded) == [False, False, True]  # the state in the window after t
    assert list(ds.switched) == [False, False, True]
    assert mape_percent(ds.actual_c, ds.actual_c) == 0.0


@pytest.mark.train
def test_tiny_train_exports_a_torch_free_model(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from deepnncar.resources.forecaster_train import plot_predictions, train_forecaster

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
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root,
                         env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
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
    code = _cli(["train-forecaster", "--data", str(tmp_path / "sim.jsonl"), "--simulate", "1.5", "--epochs", "3",
                 "--out", str(out)])
    assert code == 0
    model = Forecaster.load(out)
    assert model.meta.metrics["n_test"] > 0
    assert "simulate_thermal_log(1.5 h, seed 0" in model.meta.trained_on
    assert (tmp_path / "models" / "fc.png").exists()
    with pytest.raises(UserError, match="no such file"):
        _cli(["train-forecaster", "--data", str(tmp_path / "missing.jsonl"), "--out", str(out)])
    with pytest.raises(UserError, match="exactly one log file"):
        _cli(["train-forecaster", "--data", str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl"),
              "--simulate", "1", "--out", str(out)])
