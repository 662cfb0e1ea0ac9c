"""Steering MSE (duty %^2) of LEC models on labelled datasets, with a block bootstrap: shipped vs candidate.

The validation MSE a search reports is the minimum over every epoch of every trial on one held-out set of 17 blocks
(docs/lec.md "Training"), so it is biased low and its spread is that of 17 blocks. This script scores models on
data none of them was trained or selected on (e.g. a fresh `deepnncar collect` with other seeds), through
`LecModel.predict` as the car runs it (ONNX, clipped to the servo range), and gives each model's MSE, the paired
difference and their 95 % intervals from resampling whole blocks of --block consecutive frames (the split's unit).
With --split-seed the datasets are the training data and only the validation blocks `deepnncar train --seed S` held
out are scored (the same split, deepnncar.lec.train.split_blocks).

Usage: python scripts/lec_heldout.py --model models/lec.onnx --model CAND.onnx --data D1,D2 [--split-seed 0]
       [--block 60] [--boot 2000] [--out J]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from deepnncar.errors import EXIT_USER_ERROR, UserError
from deepnncar.lec.dataset import load_image, read_dataset
from deepnncar.lec.inference import LecModel


def load_records(dirs: list[Path], block_len: int) -> tuple[list, np.ndarray]:
    """Every record of the datasets in order, and its block number (numbered as deepnncar.lec.train numbers them)."""
    records, blocks, next_block = [], [], 0
    for d in dirs:
        recs = read_dataset(d)
        if not recs:
            raise UserError(str(d), "dataset has no records")
        records += recs
        blocks += [next_block + i // block_len for i in range(len(recs))]
        next_block = blocks[-1] + 1
    return records, np.asarray(blocks)


def squared_errors(model: LecModel, records: list) -> np.ndarray:
    """(prediction - label)^2 in duty %^2 for each record, ν = the record's commanded throttle duty (docs/lec.md)."""
    return np.array([(model.predict(load_image(r), r.throttle_duty) - r.steering_duty) ** 2 for r in records])


def _label(path: Path) -> str:
    """A model's name in the report: its folder and file (the full path is a machine path)."""
    return f"{path.parent.name}/{path.name}"


def block_bootstrap(values: np.ndarray, block: np.ndarray, n_boot: int, seed: int) -> tuple[float, float]:
    """95 % interval of the mean of `values`, resampling whole blocks with replacement."""
    ids = np.unique(block)
    sums = np.array([values[block == b].sum() for b in ids])
    counts = np.array([(block == b).sum() for b in ids])
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(ids), size=(n_boot, len(ids)))
    means = sums[pick].sum(axis=1) / counts[pick].sum(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", action="append", required=True, type=Path, help="an ONNX model (repeat); first = base")
    ap.add_argument("--data", required=True, help="dataset folders, comma-separated")
    ap.add_argument("--split-seed", type=int, help="score only the validation blocks `train --seed S` held out")
    ap.add_argument("--block", type=int, default=60, help="frames per block (the training split's unit)")
    ap.add_argument("--boot", type=int, default=2000, help="bootstrap resamples")
    ap.add_argument("--out", type=Path, help="write the figures as JSON here")
    args = ap.parse_args()
    try:
        report = score(args)
    except UserError as err:  # one line, exit 2
        print(err, file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None
    text = json.dumps(report, indent=1)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")


def score(args: argparse.Namespace) -> dict:
    dirs = [Path(x) for x in args.data.split(",") if x]
    records, block = load_records(dirs, args.block)
    if args.split_seed is not None:
        from deepnncar.lec.train import TrainParams, split_blocks

        _, idx = split_blocks(block, TrainParams().val_fraction, np.random.default_rng(args.split_seed))
        records, block = [records[i] for i in idx], block[idx]
    errors = {}
    report: dict = {
        "data": [{"dir": d.name, "records": len(read_dataset(d))} for d in dirs],
        "scored_records": len(records),
        "blocks": len(np.unique(block)),
        "split_seed": args.split_seed,
        "models": [],
    }
    for path in args.model:
        model = LecModel.load(path, backend="onnxruntime")
        errors[path] = squared_errors(model, records)
        lo, hi = block_bootstrap(errors[path], block, args.boot, seed=0)
        report["models"].append(
            {
                "model": _label(path),
                "onnx_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                "mse_duty2": float(errors[path].mean()),
                "ci95_duty2": [lo, hi],
            }
        )
    base = args.model[0]
    for path in args.model[1:]:
        diff = errors[path] - errors[base]
        lo, hi = block_bootstrap(diff, block, args.boot, seed=0)
        report.setdefault("paired_difference", []).append(
            {
                "model": _label(path),
                "minus": _label(base),
                "mse_duty2": float(diff.mean()),
                "ci95_duty2": [lo, hi],
            }
        )
    return report


if __name__ == "__main__":
    main()
