"""`deepnncar calibrate`: interactive steering/throttle PWM calibration on the car; writes configs/car.yaml."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="interactive PWM calibration (steering trim/range, throttle neutral/arming/band) -> configs/car.yaml",
        description="Run on the car with the stack stopped and the wheels off the ground. Each step: type a duty %% "
        "to try it, Enter to keep it. The config is written atomically and validated by loading it back.",
    )
    p.add_argument(
        "--config", type=Path, help="config to start from (default: the car config, configs/car.yaml, if it exists)"
    )
    p.add_argument(
        "--out", type=Path, help="where to write (default: configs/car.yaml, which `deepnncar up --hal car` loads)"
    )
    p.add_argument("--dry-run", action="store_true", help="no PWM: print the duties instead (to rehearse)")
    p.set_defaults(func=run)


class PrintPwm:
    """--dry-run: say what would be applied."""

    def set_duty(self, steering_duty: float, throttle_duty: float) -> None:
        print(f"  [dry run] steering {steering_duty:.3f} %  throttle {throttle_duty:.3f} %")

    def neutral(self) -> None:
        print("  [dry run] neutral")

    def close(self) -> None:
        self.neutral()


def run(args: argparse.Namespace) -> int:
    from deepnncar import paths
    from deepnncar.calibration import TRY_LIMITS, base_mapping, run_calibration
    from deepnncar.hal.interfaces import PwmOutputs

    default = paths.car_config_path()
    base = args.config or (default if default.exists() else None)
    out = args.out or default
    if args.dry_run:
        pwm: PwmOutputs = PrintPwm()
    else:
        from deepnncar.hal.car.factory import open_pwm

        _, cfg = base_mapping(base)
        lo, hi = TRY_LIMITS  # let the driver pass what the user tries; the written config limits the runtime
        wide = cfg.car.model_copy(update={"steering_duty_min": lo, "steering_duty_max": hi, "throttle_duty_max": hi})
        pwm = open_pwm(wide)
    try:
        run_calibration(base, out, pwm, input, print)
    finally:
        pwm.close()
    if out.resolve() == default.resolve():
        print("`deepnncar up --hal car` loads this file whenever no --config is given.")
    return 0
