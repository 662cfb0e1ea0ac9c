"""Train pipeline smoke test: collect a few hundred simulated frames, train one epoch, load and predict.

Needs torch (the train extra); skipped without it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.train
torch = pytest.importorskip("torch")

from deepnncar.errors import UserError  # noqa: E402
from deepnncar.lec.dataset import DatasetRecorder, read_dataset  # noqa: E402
from deepnncar.lec.inference import LecModel  # noqa: E402
from deepnncar.lec.model import DaveIISpeed, layer_table  # noqa: E402
from deepnncar.lec.preprocess import preprocess, speed_feature  # noqa: E402
from deepnncar.lec.train import train  # noqa: E402
from deepnncar.paths import tracks_dir  # noqa: E402


def test_layer_table_matches_the_paper_shape() -> None:
    rows, total = layer_table()
    convs = [r for r in rows if r["type"] == "Conv2d"]
    fcs = [r for r in rows if r["type"] == "Linear"]
    assert [r["output_shape"][0] for r in convs] == [24, 36, 48, 64, 64]
    assert convs[-1]["output_shape"] == [64, 1, 18]  # 1152 features, as in DAVE-II
    assert len(fcs) == 6  # the paper: six fully connected layers
    assert fcs[-1]["output_shape"] == [1]
    assert total == sum(r["params"] for r in rows) == sum(p.numel() for p in DaveIISpeed().parameters())


def _synthetic_dataset(d: Path, n: int, seed: int) -> None:
    """A bright vertical stripe whose position sets the steering: learnable in one epoch."""
    rng = np.random.default_rng(seed)
    with DatasetRecorder(d, durable=False) as rec:
        for i in range(n):
            img = np.full((240, 320, 3), 90, np.uint8)
            x = int(rng.integers(40, 280))
            img[:, x - 12 : x + 12] = 255
            rec.write(img, 10.0 + 10.0 * x / 320.0, 15.6, float(rng.uniform(0.25, 0.65)), i / 30.0)


def _check_model(prefix: Path, dataset: Path) -> None:
    meta = json.loads(prefix.with_suffix(".json").read_text())
    assert meta["param_count"] == layer_table()[1]
    assert meta["onnx_opset"] == 13
    assert meta["onnx_parity_max_abs_scaled"] < 1e-4
    assert meta["validation"]["mse_duty2"] == pytest.approx(25 * meta["validation"]["mse_scaled"])
    assert meta["data"][0]["records"] == len(read_dataset(dataset))
    assert len(meta["data"][0]["sha256"]) == 64
    assert prefix.with_suffix(".png").stat().st_size > 1000
    for backend in ("onnxruntime", "opencv"):
        model = LecModel.load(prefix.with_suffix(".onnx"), backend=backend)
        theta = model.predict(np.zeros((240, 320, 3), np.uint8), 15.6)
        assert 10.0 <= theta <= 20.0


def test_train_exports_a_model_that_matches_torch(tmp_path: Path) -> None:
    data = tmp_path / "ds"
    _synthetic_dataset(data, 200, seed=0)
    prefix = tmp_path / "m" / "lec"
    meta = train([data], prefix, search=1, epochs=1, seed=0, progress=False, log=lambda _s: None)
    _check_model(prefix, data)
    assert meta["training"]["trials"][0]["epochs_run"] == 1
    # refuses to overwrite without force
    with pytest.raises(UserError, match="already exists"):
        train([data], prefix, epochs=1, progress=False, log=lambda _s: None)


def test_cosine_schedule_anneals_the_rate_to_zero_over_the_trial(tmp_path: Path) -> None:
    from deepnncar.lec.train import TrainParams

    data = tmp_path / "ds"
    _synthetic_dataset(data, 200, seed=0)
    runs = {}
    for cosine in (True, False):
        params = TrainParams(cosine_lr=cosine, default_lr=1e-3)
        meta = train(
            [data], tmp_path / f"m{cosine}" / "lec", epochs=2, progress=False, params=params, log=lambda _s: None
        )
        runs[cosine] = meta["training"]["trials"][0]
    assert runs[True]["epochs_run"] == runs[False]["epochs_run"] == 2
    assert runs[True]["final_lr"] == pytest.approx(0.0, abs=1e-9)  # cos(pi) at the last batch of the last epoch
    assert runs[False]["final_lr"] == pytest.approx(1e-3)


def test_onnx_matches_torch_within_1e4(tmp_path: Path) -> None:
    from deepnncar.lec.train import build_metadata, export_onnx

    torch.manual_seed(0)
    net = DaveIISpeed().eval()
    path = tmp_path / "p.onnx"
    export_onnx(net, path)
    path.with_suffix(".json").write_text(json.dumps(build_metadata(*layer_table(net))))
    rng = np.random.default_rng(0)
    for backend in ("onnxruntime", "opencv"):
        model = LecModel.load(path, backend=backend)
        for _ in range(3):
            image = preprocess(rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8))
            speed = np.array([[speed_feature(float(rng.uniform(15.58, 15.70)))]], np.float32)
            with torch.no_grad():
                ref = float(net(torch.from_numpy(image), torch.from_numpy(speed))[0, 0])
            assert float(model.run_raw(image, speed)[0, 0]) == pytest.approx(ref, abs=1e-4)


def test_collect_then_train_then_predict(tmp_path: Path) -> None:
    pytest.importorskip("deepnncar.sim.world")
    pytest.importorskip("deepnncar.sim.expert")
    from deepnncar.lec.collect import collect

    track = tracks_dir() / "track1.yaml"
    if not track.exists():
        pytest.skip("configs/tracks/track1.yaml not shipped yet")
    data = tmp_path / "sim"
    n = collect([track], 240, data, seed=1, progress=False, log=lambda _s: None, driver="expert")
    assert n == 240
    records = read_dataset(data)
    assert len(records) == 240
    assert all(10.0 <= r.steering_duty <= 20.0 for r in records)
    perturbed = [r for r in records if r.extra["perturbed"]]
    assert perturbed, "seed 1 perturbs within 8 s"
    # the label stays the expert's; only the applied command carries the offset
    for r in perturbed:
        applied = r.extra["applied_steering_duty"]
        assert abs(applied - r.steering_duty) > 1.0 or applied in (10.0, 20.0)
    truth_speeds = np.array([r.extra["truth_speed_mps"] for r in records])
    assert truth_speeds.max() > 0.2  # the car actually drove
    prefix = tmp_path / "lec"
    train([data], prefix, search=1, epochs=1, seed=0, progress=False, log=lambda _s: None)
    _check_model(prefix, data)


def test_photometric_augmentation_scales_brightness_and_shifts_rows() -> None:
    from deepnncar.lec.train import augment_photometric

    images = np.tile(np.linspace(0.1, 0.6, 66, dtype=np.float32)[None, None, :, None], (200, 3, 1, 200))
    assert np.array_equal(augment_photometric(images, np.random.default_rng(0), 0.0, 0), images)  # off: unchanged
    bright = augment_photometric(images, np.random.default_rng(0), 0.2, 0)
    ratio = bright[:, 0, 30, 0] / images[:, 0, 30, 0]
    assert 0.8 - 1e-6 <= ratio.min() < 0.85 and 1.15 < ratio.max() <= 1.2 + 1e-6  # U(0.8, 1.2), image by image
    assert np.allclose(bright / images, ratio[:, None, None, None], atol=1e-5)  # one factor per image
    shifted = augment_photometric(images, np.random.default_rng(1), 0.0, 2)
    column = images[0, 0, :, 0]
    seen = set()
    for img in shifted:
        k = 33 - int(np.argmin(np.abs(column - img[0, 33, 0])))  # row 33 now shows row 33 - k
        assert -2 <= k <= 2
        rows = np.clip(np.arange(66) - k, 0, 65)
        assert np.array_equal(img, images[0][:, rows, :])  # a whole-row shift, the edge row repeated
        seen.add(k)
    assert seen == {-2, -1, 0, 1, 2}
    assert np.array_equal(images[0, 0, :, 0], column)  # the input is not modified


def test_patience_flag_reaches_the_trials_and_defaults_to_three(tmp_path: Path, monkeypatch) -> None:
    """`deepnncar train --patience N` sets early stopping (docs/lec.md "Seventh pass"); without it, TrainParams' 3."""
    import deepnncar.lec.train as train_module
    from deepnncar.cli import main

    seen = []
    monkeypatch.setattr(train_module, "train", lambda *_a, params, **_k: seen.append(params.patience))
    data = tmp_path / "ds"
    data.mkdir()
    base = ["train", "--data", str(data), "--out", str(tmp_path / "m" / "lec")]
    assert main(base) == 0
    assert main([*base, "--patience", "12"]) == 0
    assert seen == [3, 12]
    with pytest.raises(SystemExit):
        main([*base, "--patience", "0"])
