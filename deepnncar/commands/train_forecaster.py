"""`deepnncar train-forecaster`: train the temperature forecaster (paper, 'Temperature Forecasting') on monitoring
logs, or on hours of simulated samples, and export it for torch-free inference (<out>.npz + <out>.json + <out>.png)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from deepnncar.commands.common import positive_float
from deepnncar.errors import UserError


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text}")
    return value


def _features(text: str) -> list[str]:
    from deepnncar.resources.forecaster import KNOWN_FEATURES

    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in KNOWN_FEATURES]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"choose from {', '.join(KNOWN_FEATURES)}")
    return names


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from deepnncar.lab.forecaster_train import LOSSES
    from deepnncar.paths import models_dir
    from deepnncar.resources.forecaster import DEFAULT_FEATURES

    p = subparsers.add_parser("train-forecaster", help="train the temperature forecaster (needs torch)")
    p.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        help="sample logs (JSON lines, or the authors' CSV like data/real-car/rpi3-thermal.csv) or "
        "folders of *.jsonl; with --simulate, the one log file to write",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=models_dir() / "forecaster",
        help="model stem: writes <out>.npz, <out>.json and <out>.png (default models/forecaster)",
    )
    p.add_argument(
        "--simulate",
        type=positive_float,
        metavar="HOURS",
        help="first generate HOURS of simulated samples from the thermal model into --data",
    )
    p.add_argument(
        "--test-data", type=Path, nargs="+", help="held-out logs (default: the last --holdout of the training pairs)"
    )
    p.add_argument(
        "--simulate-test",
        type=positive_float,
        metavar="HOURS",
        help="generate HOURS of held-out simulated samples (another seed) into --test-data",
    )
    p.add_argument("--holdout", type=_fraction, default=0.2, help="held-out fraction without --test-data")
    p.add_argument("--epochs", type=int, default=200, help="training epochs (paper: 200)")
    p.add_argument("--horizon-s", type=positive_float, default=30.0, help="forecast horizon in s (paper: 30)")
    p.add_argument(
        "--period-s",
        type=positive_float,
        default=30.0,
        help="monitoring period in s (simulated logs; the rows of a CSV log)",
    )
    p.add_argument("--features", type=_features, default=list(DEFAULT_FEATURES), help="comma-separated inputs")
    p.add_argument("--activation", choices=("relu", "tanh"), default="relu")
    p.add_argument("--loss", choices=LOSSES, default="mse", help="l1 fits the median, the minimiser of the MAPE")
    p.add_argument(
        "--snap-c",
        type=float,
        default=0.0,
        metavar="STEP",
        help="snap forecasts to the sensor's grid of STEP °C (0 = off; the real Pi 3: 0.538)",
    )
    p.add_argument(
        "--change-clip-c", type=float, default=0.0, metavar="C", help="clip the temp_change_K inputs to ±C °C (0 = off)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation and the training")
    p.set_defaults(func=run)


def _log_files(paths: list[Path], flag: str) -> list[Path]:
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.jsonl"))
            if not found:
                raise UserError(str(path), "folder holds no *.jsonl sample logs")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise UserError(str(path), f"{flag}: no such file or folder")
    return files


def _simulate(paths: list[Path] | None, hours: float, seed: int, period_s: float, flag: str) -> None:
    from deepnncar.lab.forecaster_train import simulate_thermal_log
    from deepnncar.resources.monitor import write_samples
    from deepnncar.sim.thermal import ThermalParams

    if not paths or len(paths) != 1 or paths[0].is_dir():
        raise UserError(flag, "give exactly one log file to write the simulated samples to")
    try:
        samples = simulate_thermal_log(hours, seed=seed, period_s=period_s, sensor_step_c=ThermalParams().sensor_step_c)
    except ImportError as exc:
        raise UserError("deepnncar.sim.thermal", f"the thermal model is not available: {exc}") from exc
    write_samples(paths[0], samples)
    print(f"simulated {hours:g} h -> {len(samples)} samples in {paths[0]}")


def _describe(files: list[Path], simulated_h: float | None, seed: int, period_s: float) -> str:
    if simulated_h is not None:  # the data are reproducible from these, wherever the log was written
        return f"simulate_thermal_log({simulated_h:g} h, seed {seed}, period {period_s:g} s)"
    return ", ".join(f.name for f in files)


def run(args: argparse.Namespace) -> int:
    try:
        import torch  # noqa: F401  (only to fail early with a clear message)
    except ImportError as exc:
        raise UserError("torch", "not installed; install the train extra (pip install torch==2.13.0)") from exc
    from deepnncar.lab.forecaster_train import plot_predictions, read_log, train_forecaster
    from deepnncar.resources.forecaster import model_paths

    if args.simulate_test is not None and not args.test_data:
        raise UserError("--simulate-test", "needs --test-data, the file to write the held-out samples to")
    if args.simulate is not None:
        _simulate(args.data, args.simulate, args.seed, args.period_s, "--data")
    if args.simulate_test is not None:
        _simulate(args.test_data, args.simulate_test, args.seed + 1, args.period_s, "--test-data")

    train_files = _log_files(args.data, "--data")
    test_files = _log_files(args.test_data, "--test-data") if args.test_data else []
    if not 0.0 <= args.snap_c <= 5.0 or not 0.0 <= args.change_clip_c <= 50.0:
        raise UserError("--snap-c/--change-clip-c", "must be in 0..5 and 0..50 °C")
    train_logs = [read_log(f, args.period_s) for f in train_files]
    test_logs = [read_log(f, args.period_s) for f in test_files]
    for f, log in zip(train_files + test_files, train_logs + test_logs, strict=True):
        if len(log) < 2:
            raise UserError(str(f), "needs at least two samples")
    described = "train: " + _describe(train_files, args.simulate, args.seed, args.period_s)
    if test_files:
        described += "; test: " + _describe(test_files, args.simulate_test, args.seed + 1, args.period_s)
    else:
        described += f"; test: the pairs in the last {args.holdout:g} of each log's samples, in time order"
    try:
        model, report, test = train_forecaster(
            train_logs,
            test_logs or None,
            holdout_fraction=args.holdout,
            horizon_s=args.horizon_s,
            epochs=args.epochs,
            features=args.features,
            activation=args.activation,
            seed=args.seed,
            loss_name=args.loss,
            output_step_c=args.snap_c,
            change_clip_c=args.change_clip_c,
            trained_on=described,
        )
    except ValueError as exc:
        raise UserError("--data", str(exc)) from exc
    npz_path, json_path = model_paths(args.out)
    model.save(npz_path)
    plot = npz_path.with_suffix(".png")
    plot_predictions(plot, model, test, report)
    print(json.dumps(report.as_dict()))
    print(
        f"held-out MAPE {report.mape_percent:.3f} % over {report.n_test} predictions "
        f"(persistence {report.persistence_mape_percent:.3f} %); wrote {npz_path}, {json_path}, {plot}"
    )
    return 0
