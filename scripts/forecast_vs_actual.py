"""Forecast vs actual temperature for the report, on the real Pi 3's log: the shipped forecaster predicts one
period ahead on the held-out last 30 % of data/real-car/rpi3-thermal.csv (the rows it was not trained on); writes
CSV (t_s, actual_c, predicted_c), the held-out rows as a monitoring log (JSON lines), and the figures as JSON.

    .venv/bin/python scripts/forecast_vs_actual.py --out /tmp/forecast [--model models/forecaster]
    deepnncar report --out DIR --forecast /tmp/forecast/forecast.csv --monitor-log /tmp/forecast/monitor.jsonl
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from deepnncar.lab.forecaster_train import evaluate, read_authors_log, split_train_test
from deepnncar.paths import models_dir, project_root
from deepnncar.resources.forecaster import Forecaster
from deepnncar.resources.monitor import write_samples

HOLDOUT = 0.3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--csv", type=Path, default=project_root() / "data" / "real-car" / "rpi3-thermal.csv")
    parser.add_argument("--model", type=Path, default=models_dir() / "forecaster")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    model = Forecaster.load(args.model)
    samples = read_authors_log(args.csv, model.meta.sample_period_s)
    _, test = split_train_test(
        [samples], None, HOLDOUT, model.horizon_s, model.meta.sample_period_s, model.meta.features
    )
    predicted = test.temperature_c + model.predict_delta(test.x)
    with open(args.out / "forecast.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["t_s", "actual_c", "predicted_c"])
        for row in zip(test.t_s, test.actual_c, predicted, strict=True):
            writer.writerow([f"{v:.3f}" for v in row])
    t_first = float(test.t_s[0] - model.horizon_s)
    write_samples(args.out / "monitor.jsonl", [s for s in samples if s.t_s >= t_first])
    report = evaluate(model, test).as_dict()
    (args.out / "forecast.json").write_text(
        json.dumps({"model": str(args.model), "csv": str(args.csv), "holdout": HOLDOUT, **report}, indent=2) + "\n"
    )
    print(
        f"{len(test)} held-out predictions: MAPE {report['mape_percent']:.3f} % (persistence "
        f"{report['persistence_mape_percent']:.3f} %); in the rows after offload switches "
        f"{report['after_switch_mape_percent']:.3f} % (persistence "
        f"{report['after_switch_persistence_mape_percent']:.3f}"
        f" %) -> {args.out}"
    )


if __name__ == "__main__":
    main()
