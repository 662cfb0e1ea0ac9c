"""Held-out forecast vs actual temperature for the report: simulate a thermal log the shipped forecaster never saw,
predict 30 s ahead at every sample, write CSV (t_s, actual_c, predicted_c) and the monitoring log (JSON lines).

    .venv/bin/python scripts/forecast_vs_actual.py --hours 2 --seed 7 --out /tmp/forecast
    deepnncar report --out DIR --forecast /tmp/forecast/forecast.csv --monitor-log /tmp/forecast/monitor.jsonl
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from deepnncar.paths import models_dir
from deepnncar.resources.forecaster import Forecaster
from deepnncar.resources.forecaster_train import build_dataset, mape_percent, simulate_thermal_log
from deepnncar.resources.monitor import write_samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=7, help="not the training (0) or test (1) seed")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    model = Forecaster.load(models_dir() / "forecaster")
    samples = simulate_thermal_log(args.hours, seed=args.seed)
    data = build_dataset(samples, model.horizon_s, 30.0, model.meta.features)
    predicted = data.temperature_c + model.predict_delta(data.x)
    with open(args.out / "forecast.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["t_s", "actual_c", "predicted_c"])
        for row in zip(data.t_s, data.actual_c, predicted, strict=True):
            writer.writerow([f"{v:.3f}" for v in row])
    write_samples(args.out / "monitor.jsonl", samples)
    print(f"{len(data)} predictions, MAPE {mape_percent(data.actual_c, predicted):.3f} % -> {args.out}")


if __name__ == "__main__":
    main()
