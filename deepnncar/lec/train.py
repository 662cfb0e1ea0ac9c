"""Train the LEC (paper section 'LEC Controller'): random search over learning rate and epochs, MSE on held-out data.

Writes NAME.onnx (batch 1, static shapes, inputs `image` and `speed`, opset 13), NAME.json (metadata read by
deepnncar.lec.inference) and NAME.png (training curves). Imports torch: training only.

The paper's "MSE < 0.1" is on the steering PWM duty cycle, i.e. duty %^2 (val_mse_duty2 here); the network itself is
fit in scaled units (theta - 15) / 5, where the same error is 25 times smaller (val_mse_scaled).
"""

from __future__ import annotations

import copy
import hashlib
import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from tqdm import tqdm

from deepnncar.actuation import ActuationParams
from deepnncar.atomic import atomic_path, atomic_write
from deepnncar.errors import UserError
from deepnncar.lec.dataset import (
    decode_image,
    detect_format,
    read_dataset,
    read_image_bytes,
)
from deepnncar.lec.inference import METADATA_FORMAT, METADATA_VERSION, LecModel
from deepnncar.lec.preprocess import (
    CHANNEL_ORDER,
    IMAGE_SCALE,
    IMAGE_SHAPE_CHW,
    STEERING_DUTY_RANGE,
    THROTTLE_DUTY_RANGE,
    normalise_batch,
    resize_frame,
    speed_feature,
    steering_to_scaled,
)

ONNX_OPSET = 13


class TrainParams(BaseModel):
    """Training hyper-parameters; the searched ones are sampled from the ranges given here."""

    model_config = ConfigDict(extra="forbid")
    default_lr: float = Field(1e-3, gt=0, le=1, description="learning rate of search trial 0")
    lr_range: tuple[float, float] = Field(
        (1e-4, 3e-3),
        description="log-uniform range for random search "
        "(paper 'LEC Controller': random search over learning rate and epochs)",
    )
    batch_size: int = Field(64, ge=1, le=4096)
    val_fraction: float = Field(1 / 7, gt=0, lt=1, description="held out, like the paper's 6000 train / 1000 test")
    block_len: int = Field(
        60,
        ge=1,
        description="validation is whole blocks of consecutive frames (2 s at 30 Hz) "
        "so neighbouring near-duplicate frames do not leak across the split",
    )
    patience: int = Field(3, ge=1, description="early stopping: epochs without a better validation MSE")
    cosine_lr: bool = Field(
        True,
        description="anneal the learning rate to 0 over the trial's epochs (cosine, per batch), so the searched "
        "epoch count sets the schedule and the last epochs do not jump by the constant rate's step",
    )
    dropout: float = Field(0.2, ge=0, lt=1)
    weight_decay: float = Field(1e-5, ge=0)
    flip_augment: bool = Field(True, description="mirror half the training images and their steering")
    brightness_augment: float = Field(
        0.2,
        ge=0,
        lt=1,
        description="scale each training image's brightness by U(1-b, 1+b): the lamps, the exposure and the tarp's "
        "sheen differ from place to place and run to run (docs/lec.md)",
    )
    shift_augment_rows: int = Field(
        2,
        ge=0,
        le=10,
        description="shift each training image up or down by up to this many rows of the 66 (edge rows repeated): "
        "the camera pitches on the tarp's wrinkles; a vertical shift leaves the steering label as it is (docs/lec.md)",
    )
    torch_threads: int = Field(2, ge=1, le=64)


@dataclass
class LoadedData:
    frames: np.ndarray  # (N, 66, 200, 3) uint8, resize_frame output
    speed: np.ndarray  # (N, 1) float32, speed_feature(speed_pwm)
    target: np.ndarray  # (N, 1) float32, scaled steering
    block: np.ndarray  # (N,) int, split unit
    sources: list[dict[str, Any]]


def output_paths(out_prefix: str | Path) -> dict[str, Path]:
    prefix = Path(out_prefix)
    if prefix.suffix in (".onnx", ".json"):
        prefix = prefix.with_suffix("")
    return {ext: prefix.with_name(prefix.name + "." + ext) for ext in ("onnx", "json", "png")}


def load_training_data(data_dirs: Sequence[str | Path], block_len: int, progress: bool = True) -> LoadedData:
    frames, speeds, targets, blocks, sources = [], [], [], [], []
    next_block = 0
    for d in data_dirs:
        records = read_dataset(d)
        if not records:
            raise UserError(str(d), "dataset has no records")
        digest = hashlib.sha256()
        for i, rec in enumerate(tqdm(records, desc=f"load {Path(d).name}", disable=not progress, leave=False)):
            data = read_image_bytes(rec)
            label = [rec.steering_duty, rec.throttle_duty, rec.speed_mps, rec.time_s]
            digest.update(json.dumps(label).encode())
            digest.update(data)
            frames.append(resize_frame(decode_image(data, rec.image_path)))
            speeds.append(speed_feature(rec.throttle_duty))  # nu: the duty commanded with this frame (docs/lec.md)
            targets.append(steering_to_scaled(rec.steering_duty))
            blocks.append(next_block + i // block_len)
        next_block = blocks[-1] + 1
        sources.append(
            {"dir": str(d), "format": detect_format(d), "records": len(records), "sha256": digest.hexdigest()}
        )
    return LoadedData(
        frames=np.stack(frames),
        speed=np.asarray(speeds, np.float32)[:, None],
        target=np.asarray(targets, np.float32)[:, None],
        block=np.asarray(blocks),
        sources=sources,
    )


def split_blocks(block: np.ndarray, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Indices (train, val): a random val_fraction of the blocks, at least one, and at least one left to train."""
    ids = np.unique(block)
    if len(ids) < 2:
        raise UserError("training data", f"too few records to hold out validation blocks ({len(block)} records)")
    n_val = min(len(ids) - 1, max(1, round(len(ids) * val_fraction)))
    val_ids = rng.choice(ids, size=n_val, replace=False)
    is_val = np.isin(block, val_ids)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _batches(idx: np.ndarray, batch_size: int) -> list[np.ndarray]:
    return [idx[i : i + batch_size] for i in range(0, len(idx), batch_size)]


def augment_photometric(images: np.ndarray, rng: np.random.Generator, brightness: float, shift_rows: int) -> np.ndarray:
    """(N, 3, H, W) float32 in [0, 1] -> each image's brightness scaled by U(1-b, 1+b) (clipped to [0, 1]) and
    shifted vertically by an integer in [-shift_rows, shift_rows], the rows shifted in repeating the edge row."""
    out = images
    if brightness > 0:
        scale = rng.uniform(1.0 - brightness, 1.0 + brightness, size=(len(out), 1, 1, 1)).astype(np.float32)
        out = np.clip(out * scale, 0.0, 1.0)
    if shift_rows > 0:
        out = out.copy() if out is images else out
        height = out.shape[2]
        for i, k in enumerate(rng.integers(-shift_rows, shift_rows + 1, size=len(out))):
            rows = np.clip(np.arange(height) - k, 0, height - 1)  # row r shows what row r - k showed
            out[i] = out[i][:, rows, :]
    return out


def _to_tensors(
    data: LoadedData,
    idx: np.ndarray,
    flip: np.ndarray | None = None,
    augment: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[Any, Any, Any]:
    import torch

    frames = data.frames[idx]
    target = data.target[idx].copy()
    if flip is not None and flip.any():
        frames = frames.copy()
        frames[flip] = frames[flip, :, ::-1, :]
        target[flip] = -target[flip]  # scaled steering is symmetric about 0: a flipped image mirrors it
    images = normalise_batch(frames)
    if augment is not None:
        images = np.ascontiguousarray(augment(images))
    return (torch.from_numpy(images), torch.from_numpy(data.speed[idx]), torch.from_numpy(target))


def evaluate(model: Any, data: LoadedData, idx: np.ndarray, batch_size: int) -> float:
    """Mean squared error in scaled units over idx."""
    import torch

    model.train(False)
    total, n = 0.0, 0
    with torch.no_grad():
        for b in _batches(idx, batch_size):
            image, speed, target = _to_tensors(data, b)
            total += float(((model(image, speed) - target) ** 2).sum())
            n += len(b)
    return total / max(n, 1)


def train_trial(
    data: LoadedData,
    train_idx: np.ndarray,
    val_idx: np.ndarray,
    lr: float,
    max_epochs: int,
    params: TrainParams,
    seed: int,
    progress: bool,
    label: str,
    log: Callable[[str], None] = print,
) -> tuple[Any, dict[str, Any]]:
    """One run of Adam with early stopping; returns the best-validation model and its history."""
    import torch

    from deepnncar.lec.model import DaveIISpeed

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    def augment(images: np.ndarray) -> np.ndarray:
        return augment_photometric(images, rng, params.brightness_augment, params.shift_augment_rows)

    model = DaveIISpeed(dropout=params.dropout)
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=params.weight_decay)
    steps = max_epochs * len(_batches(train_idx, params.batch_size))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps) if params.cosine_lr else None
    history: dict[str, Any] = {"lr": lr, "max_epochs": max_epochs, "train_mse_scaled": [], "val_mse_scaled": []}
    best_val, best_state, best_epoch, stale = math.inf, None, 0, 0
    for epoch in range(1, max_epochs + 1):
        model.train()
        order = rng.permutation(train_idx)
        total, n = 0.0, 0
        bar = tqdm(
            _batches(order, params.batch_size),
            desc=f"{label} epoch {epoch}/{max_epochs}",
            disable=not progress,
            leave=False,
        )
        for b in bar:
            flip = rng.random(len(b)) < 0.5 if params.flip_augment else None
            image, speed, target = _to_tensors(data, b, flip, augment)
            loss = torch.nn.functional.mse_loss(model(image, speed), target)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            total += loss.item() * len(b)
            n += len(b)
            bar.set_postfix(mse=f"{total / n:.4f}")
        val = evaluate(model, data, val_idx, params.batch_size)
        history["train_mse_scaled"].append(total / n)
        history["val_mse_scaled"].append(val)
        line = f"{label} epoch {epoch}: train {total / n:.5f} val {val:.5f} (scaled MSE), val {val * 25:.4f} duty%^2"
        (tqdm.write if progress else log)(line)
        if val < best_val:
            best_val, best_state, best_epoch, stale = val, copy.deepcopy(model.state_dict()), epoch, 0
        else:
            stale += 1
            if stale >= params.patience:
                break
    assert best_state is not None
    model.load_state_dict(best_state)
    model.train(False)
    history.update(
        best_epoch=best_epoch,
        best_val_mse_scaled=best_val,
        epochs_run=len(history["val_mse_scaled"]),
        final_lr=float(opt.param_groups[0]["lr"]),
    )
    return model, history


def _plot(trials: list[dict[str, Any]], chosen: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, t in enumerate(trials):
        epochs = range(1, len(t["val_mse_scaled"]) + 1)
        style = "-" if i == chosen else ":"
        ax.plot(epochs, np.array(t["train_mse_scaled"]) * 25, style, label=f"trial {i + 1} train (lr {t['lr']:.1e})")
        ax.plot(epochs, np.array(t["val_mse_scaled"]) * 25, style, marker="o", label=f"trial {i + 1} validation")
    ax.axhline(0.1, color="grey", lw=0.8, ls="--", label="paper's acceptance: 0.1")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (steering duty %²)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title("LEC training (solid: chosen trial)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write(path, buf.getvalue())


def export_onnx(model: Any, path: Path) -> None:
    """Batch-1 static ONNX, opset 13, via the TorchScript exporter (dynamo=False: the dynamo one needs onnxscript)."""
    import warnings

    import torch

    image = torch.zeros(1, *IMAGE_SHAPE_CHW)
    speed = torch.zeros(1, 1)
    with warnings.catch_warnings(), atomic_path(path) as tmp:
        warnings.simplefilter("ignore", DeprecationWarning)  # the legacy exporter warns it is legacy
        torch.onnx.export(
            model.train(False),
            (image, speed),
            str(tmp),
            input_names=["image", "speed"],
            output_names=["theta_lec_scaled"],
            opset_version=ONNX_OPSET,
            dynamo=False,
        )


def build_metadata(layers: list[dict[str, Any]], param_count: int) -> dict[str, Any]:
    """The keys inference needs (see deepnncar.lec.inference.LecMetadata)."""
    return {
        "format": METADATA_FORMAT,
        "version": METADATA_VERSION,
        "image": {
            "name": "image",
            "shape": [1, *IMAGE_SHAPE_CHW],
            "layout": "NCHW",
            "channel_order": CHANNEL_ORDER,
            "scale": IMAGE_SCALE,
            "resize": "squash whole frame to 200x66, cv2.INTER_AREA",
        },
        "speed": {
            "name": "speed",
            "shape": [1, 1],
            "throttle_duty_range": list(THROTTLE_DUTY_RANGE),
            "feature": "(speed_pwm - mid) / half of throttle_duty_range; "
            "speed_pwm = the commanded throttle duty (set speed nu)",
        },
        "output": {"name": "theta_lec_scaled", "shape": [1, 1], "steering_duty_range": list(STEERING_DUTY_RANGE)},
        "onnx_opset": ONNX_OPSET,
        "layers": layers,
        "param_count": param_count,
    }


def _check_parity(model: Any, onnx_path: Path, data: LoadedData, idx: np.ndarray) -> float:
    """Largest |torch - onnxruntime| over up to 32 validation samples, in scaled units."""
    import torch

    ort_model = LecModel.load(onnx_path, backend="onnxruntime")
    worst = 0.0
    with torch.no_grad():
        for i in idx[:32]:
            image, speed, _ = _to_tensors(data, np.array([i]))
            ref = float(model(image, speed)[0, 0])
            got = float(ort_model.run_raw(image.numpy(), speed.numpy())[0, 0])
            worst = max(worst, abs(ref - got))
    return worst


def train(
    data_dirs: Sequence[str | Path],
    out_prefix: str | Path,
    search: int = 1,
    epochs: int = 10,
    seed: int = 0,
    progress: bool = True,
    force: bool = False,
    params: TrainParams | None = None,
    throttle_curve: Sequence[tuple[float, float]] | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train, pick the best of `search` trials by validation MSE, export. Returns the metadata written."""
    import torch

    params = params or TrainParams()
    throttle_curve = throttle_curve if throttle_curve is not None else ActuationParams().throttle_curve
    if search < 1 or epochs < 1:
        raise UserError("train", f"--search and --epochs must be >= 1 (got {search}, {epochs})")
    paths = output_paths(out_prefix)
    existing = [str(p) for p in paths.values() if p.exists()]
    if existing and not force:
        raise UserError(existing[0], "already exists; pass --force to overwrite")
    paths["onnx"].parent.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(params.torch_threads)
    rng = np.random.default_rng(seed)

    data = load_training_data(data_dirs, params.block_len, progress)
    train_idx, val_idx = split_blocks(data.block, params.val_fraction, rng)
    log(f"{len(data.target)} records: {len(train_idx)} train, {len(val_idx)} validation")

    trials: list[dict[str, Any]] = []
    best, meta = None, {}
    for t in range(search):
        if t == 0:
            lr, max_epochs = params.default_lr, epochs
        else:
            lo, hi = params.lr_range
            lr = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
            max_epochs = int(rng.integers(max(1, epochs // 2), epochs + 1))
        started = time.monotonic()
        model, hist = train_trial(
            data, train_idx, val_idx, lr, max_epochs, params, seed + 1000 * t, progress, f"trial {t + 1}/{search}", log
        )
        hist["seconds"] = round(time.monotonic() - started, 1)
        log(
            f"trial {t + 1}/{search}: lr {lr:.2e}, epochs {hist['epochs_run']}/{max_epochs}, best epoch "
            f"{hist['best_epoch']}, val MSE {hist['best_val_mse_scaled'] * 25:.4f} duty%^2"
        )
        trials.append(hist)
        chosen = int(np.argmin([h["best_val_mse_scaled"] for h in trials]))
        if chosen == t:
            best = model
        # Written after every trial, so a search stopped early leaves the best model so far, saying how far it got.
        meta = _write_outputs(best, paths, data, train_idx, val_idx, trials, chosen, params, throttle_curve, seed)
        meta["training"]["search"], meta["training"]["epochs"] = search, epochs
        atomic_write(paths["json"], json.dumps(meta, indent=2) + "\n")
    log(
        f"wrote {paths['onnx']}, {paths['json']}, {paths['png']}: val MSE {meta['validation']['mse_duty2']:.4f} "
        f"duty%^2 ({meta['validation']['mse_scaled']:.5f} scaled), ONNX parity {meta['onnx_parity_max_abs_scaled']:.2e}"
    )
    return meta


def _write_outputs(
    best: Any,
    paths: dict[str, Path],
    data: LoadedData,
    train_idx: np.ndarray,
    val_idx: np.ndarray,
    trials: list[dict[str, Any]],
    chosen: int,
    params: TrainParams,
    throttle_curve: Sequence[tuple[float, float]],
    seed: int,
) -> dict[str, Any]:
    """Export the chosen model and write its metadata (the trials so far, the parity check) and the search plot."""
    import torch

    from deepnncar.lec.model import layer_table

    layers, total = layer_table(best)
    export_onnx(best, paths["onnx"])
    meta = build_metadata(layers, total)
    val_scaled = trials[chosen]["best_val_mse_scaled"]
    meta.update(
        {
            "validation": {
                "mse_duty2": val_scaled * 25.0,
                "mse_scaled": val_scaled,
                "rmse_duty": math.sqrt(val_scaled * 25.0),
                "paper_threshold": "paper 'LEC Controller': MSE < 0.1, compared against mse_duty2 (duty %^2)",
                "n_train": len(train_idx),
                "n_val": len(val_idx),
                "split": f"random {params.val_fraction:.4f} of blocks of {params.block_len} consecutive records",
            },
            "data": data.sources,
            "throttle_curve": [list(p) for p in throttle_curve],
            "training": {
                "seed": seed,
                "trials_completed": len(trials),
                "chosen_trial": chosen + 1,
                "params": params.model_dump(),
                "trials": trials,
                "torch_version": torch.__version__,
            },
        }
    )
    # Metadata must exist before LecModel can load the ONNX for the parity check; it is rewritten with the result.
    atomic_write(paths["json"], json.dumps(meta, indent=2) + "\n")
    meta["onnx_parity_max_abs_scaled"] = _check_parity(best, paths["onnx"], data, val_idx)
    atomic_write(paths["json"], json.dumps(meta, indent=2) + "\n")
    _plot(trials, chosen, paths["png"])
    return meta
