"""Forecaster input ablation on the real Pi 3 log: each variant trained on the first 70 % of
data/real-car/rpi3-thermal.csv (optionally plus simulated hours) and scored one period ahead on the last 30 %,
against persistence on the same rows, overall and in the 10 rows after each offload switch.

    .venv/bin/python scripts/forecaster_ablation.py [--seeds 0,1,2] [--sim-hours 24]
        [--json docs/rm/forecaster_ablation.json]

Needs torch (the train extra). Every variant is trained with the same seeds; the table gives the mean over seeds.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepnncar.lab.forecaster_train import read_authors_log, simulate_thermal_log, train_forecaster
from deepnncar.sim.thermal import ThermalParams

PAST = ["temp_change_1", "temp_change_2", "temp_change_3"]
STEP = ThermalParams().sensor_step_c
CLIP = 0.6  # one sensor step
PAPER = ["temperature_c", "cpu_percent"]
OLD = [*PAPER, "offloaded"]
OFF = ["offloaded", "offload_switch"]


@dataclass(frozen=True)
class Variant:
    features: list[str]
    loss: str = "l1"
    snap: bool = False  # forecasts on the sensor's grid
    clip: bool = False  # past changes clipped to one sensor step
    sim: bool = False  # simulated hours added to the training set


VARIANTS: dict[str, Variant] = {
    "paper: T, CPU (MSE)": Variant(PAPER, "mse"),
    "T, CPU, offloaded (old default, MSE)": Variant(OLD, "mse"),
    "T, CPU, offloaded": Variant(OLD),
    "past T (1 lag)": Variant(PAST[:1]),
    "past T (2 lags)": Variant(PAST[:2]),
    "past T (3 lags)": Variant(PAST),
    "past T (2 lags), MSE": Variant(PAST[:2], "mse"),
    "past T (2 lags), clipped": Variant(PAST[:2], clip=True),
    "past T (2 lags), clipped, snapped": Variant(PAST[:2], snap=True, clip=True),
    "past T (3 lags), clipped": Variant(PAST, clip=True),
    "past T (2 lags), clipped, CPU": Variant([*PAST[:2], "cpu_percent"], clip=True),
    "past T (2 lags), clipped, CPU change": Variant([*PAST[:2], "cpu_change"], clip=True),
    "past T (2 lags), clipped, offload state + switch": Variant([*PAST[:2], *OFF], clip=True),
    "past T (2 lags), clipped, CPU, offload state + switch": Variant([*PAST[:2], "cpu_percent", *OFF], clip=True),
    "past T (2 lags), clipped, T": Variant([*PAST[:2], "temperature_c"], clip=True),
    "past T (2 lags), clipped + sim hours": Variant(PAST[:2], clip=True, sim=True),
    "T, CPU, offloaded + sim hours": Variant(OLD, sim=True),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--csv", type=Path, default=Path("data/real-car/rpi3-thermal.csv"))
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--sim-hours", type=float, default=24.0)
    parser.add_argument("--only", help="variant names separated by ; (default: all)")
    parser.add_argument("--json", type=Path, default=Path("docs/rm/forecaster_ablation.json"))
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    real = read_authors_log(args.csv)
    sim = simulate_thermal_log(args.sim_hours, seed=100, sensor_step_c=STEP, sensor_noise_c=0.2)
    names = args.only.split(";") if args.only else list(VARIANTS)
    results = []
    for name in names:
        v = VARIANTS[name]
        runs = []
        for seed in seeds:
            _, report, _ = train_forecaster(
                [real],
                holdout_fraction=0.3,
                features=v.features,
                loss_name=v.loss,
                output_step_c=STEP if v.snap else 0.0,
                change_clip_c=CLIP if v.clip else 0.0,
                seed=seed,
                extra_train_logs=[sim] if v.sim else (),
            )
            runs.append(report.as_dict())
        mean = {k: float(np.mean([r[k] for r in runs])) for k in ("mape_percent", "after_switch_mape_percent")}
        row = {
            "variant": name,
            "features": v.features,
            "loss": v.loss,
            "snapped": v.snap,
            "clipped": v.clip,
            "sim_hours": args.sim_hours if v.sim else 0.0,
            "seeds": seeds,
            "runs": runs,
            "mean_mape_percent": mean["mape_percent"],
            "mean_after_switch_mape_percent": mean["after_switch_mape_percent"],
            "persistence_mape_percent": runs[0]["persistence_mape_percent"],
            "after_switch_persistence_mape_percent": runs[0]["after_switch_persistence_mape_percent"],
        }
        results.append(row)
        per_seed = ", ".join(f"{r['mape_percent']:.3f}" for r in runs)
        print(
            f"{name:45s} MAPE {mean['mape_percent']:.3f} % (per seed {per_seed}; persistence "
            f"{row['persistence_mape_percent']:.3f}), after switches {mean['after_switch_mape_percent']:.3f} % "
            f"(persistence {row['after_switch_persistence_mape_percent']:.3f})",
            flush=True,
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    command = f"python scripts/forecaster_ablation.py --seeds {args.seeds} --sim-hours {args.sim_hours:g}"
    args.json.write_text(
        json.dumps(
            {
                "command": command,
                "csv": str(args.csv),
                "holdout": "last 30 % of the rows",
                "sim": f"simulate_thermal_log({args.sim_hours:g} h, seed 100, 0.2 °C noise, {STEP} °C steps)",
                "variants": results,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
