"""`deepnncar train`: train the LEC on recorded datasets and export NAME.onnx + NAME.json (+ NAME.png curves)."""

from __future__ import annotations

import argparse
from pathlib import Path

from deepnncar.commands.common import config_from_args, positive_int


def _dir_list(text: str) -> list[Path]:
    dirs = [Path(x.strip()) for x in text.split(",") if x.strip()]
    if not dirs:
        raise argparse.ArgumentTypeError("expected at least one dataset folder")
    return dirs


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the LEC (needs the train extra: torch)",
        description="Random search over learning rate and epochs, early stopping on a held-out 1/7 of the data, "
        "then ONNX export. Datasets may be ours or Donkeycar tub v2 folders.",
    )
    p.add_argument("--data", type=_dir_list, required=True, help="dataset folders, comma-separated")
    p.add_argument("--out", type=Path, required=True, help="output prefix, e.g. models/lec -> models/lec.onnx")
    p.add_argument("--search", type=positive_int, default=1, help="random-search trials (trial 1: lr 1e-3, E epochs)")
    p.add_argument("--epochs", type=positive_int, default=10, help="most epochs per trial (early stopping may cut)")
    p.add_argument(
        "--patience",
        type=positive_int,
        help="early stopping: stop a trial after this many epochs without a better validation MSE (default: "
        "TrainParams.patience, 3); a value >= --epochs runs every trial's whole learning-rate schedule (docs/lec.md)",
    )
    p.add_argument("--seed", dest="train_seed", type=int, default=0, help="seed of the split, search and init")
    p.add_argument("--threads", type=positive_int, default=2, help="torch CPU threads")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--config", type=Path, help="config YAML whose actuation.throttle_curve maps speed to nu")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.errors import UserError

    try:
        import torch  # noqa: F401
    except ImportError:
        raise UserError("train", "needs torch: pip install torch==2.13.0 && pip install -e '.[train]'") from None
    from deepnncar.lec.train import TrainParams, train

    cfg = config_from_args(args, {})
    for d in args.data:
        if not d.is_dir():
            raise UserError(str(d), "dataset folder does not exist")
    train(
        args.data,
        args.out,
        search=args.search,
        epochs=args.epochs,
        seed=args.train_seed,
        progress=not args.no_progress,
        force=args.force,
        params=TrainParams(
            torch_threads=args.threads, **({} if args.patience is None else {"patience": args.patience})
        ),
        throttle_curve=cfg.actuation.throttle_curve,
    )
    return 0
