"""Dataset recorder and readers: round trip, crash safety under SIGKILL, torn lines, tub v2, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from deepnncar.errors import UserError
from deepnncar.lec.dataset import DatasetRecorder, detect_format, load_image, read_dataset

ROOT = Path(__file__).resolve().parent.parent


def _image(rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)


def test_round_trip_keeps_labels_images_and_extras(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    images = [_image(rng) for _ in range(4)]
    with DatasetRecorder(tmp_path / "ds", image_format="png") as rec:
        for i, img in enumerate(images):
            assert rec.write(img, 10.0 + i, 15.6 + 0.01 * i, 0.1 * i, i / 30.0, track="t1", lap=i) == i
    records = read_dataset(tmp_path / "ds")
    assert detect_format(tmp_path / "ds") == "deepnncar"
    assert [r.steering_duty for r in records] == [10.0, 11.0, 12.0, 13.0]
    assert [r.throttle_duty for r in records] == pytest.approx([15.6, 15.61, 15.62, 15.63])
    assert [r.speed_mps for r in records] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert records[2].time_s == pytest.approx(2 / 30.0)
    assert records[3].extra == {"track": "t1", "lap": 3}
    for r, img in zip(records, images, strict=True):
        np.testing.assert_array_equal(load_image(r), img)  # png is lossless
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert manifest["format"] == "deepnncar-dataset" and manifest["version"] == 1


def test_reopening_appends_with_the_existing_image_format(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    with DatasetRecorder(tmp_path / "ds", image_format="png") as rec:
        rec.write(_image(rng), 15.0, 15.6, 0.2, 0.0)
    with DatasetRecorder(tmp_path / "ds", image_format="jpg") as rec:
        assert rec.count == 1
        assert rec.write(_image(rng), 12.0, 15.6, 0.2, 0.1) == 1
    records = read_dataset(tmp_path / "ds")
    assert [r.steering_duty for r in records] == [15.0, 12.0]
    assert records[1].image_path.suffix == ".png"


def test_torn_last_line_is_ignored_by_readers_and_cut_only_by_a_recorder(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    d = tmp_path / "ds"
    with DatasetRecorder(d) as rec:
        for i in range(3):
            rec.write(_image(rng), 11.0 + i, 15.6, 0.3, i / 30.0)
    path = d / "records.jsonl"
    with open(path, "ab") as f:
        f.write(b'{"index": 3, "image": "images/0000')
    before = path.read_bytes()
    assert len(read_dataset(d)) == 3
    assert path.read_bytes() == before  # reading never repairs
    with DatasetRecorder(d) as rec:
        assert rec.write(_image(rng), 19.0, 15.6, 0.3, 0.2) == 3
    assert [r.steering_duty for r in read_dataset(d)] == [11.0, 12.0, 13.0, 19.0]


WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from deepnncar.lec.dataset import DatasetRecorder
    rec = DatasetRecorder(sys.argv[1])
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    i = 0
    while True:
        idx = rec.write(image, 10.0 + (i % 100) / 10.0, 15.6, i / 1000.0, i / 30.0, seq=i)
        print(idx, flush=True)
        i += 1
""")


def test_sigkill_mid_run_loses_no_acknowledged_record(tmp_path: Path) -> None:
    d = tmp_path / "ds"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(d)], stdout=subprocess.PIPE, env=env, text=True)
    acked = []
    try:
        assert proc.stdout is not None
        while len(acked) < 25:
            line = proc.stdout.readline()
            assert line, "writer exited early"
            acked.append(int(line))
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    records = read_dataset(d)  # opens without repair
    assert len(records) >= len(acked)
    for i in acked:
        r = records[i]
        assert r.extra["seq"] == i
        assert r.steering_duty == pytest.approx(10.0 + (i % 100) / 10.0)
        assert load_image(r).shape == (240, 320, 3)
    with DatasetRecorder(d) as rec:  # and it can be appended to afterwards
        n = rec.write(np.zeros((240, 320, 3), np.uint8), 15.0, 15.6, 0.0, 99.0)
    assert len(read_dataset(d)) == n + 1


def _write_tub(d: Path, rows: list[dict], deleted: list[int]) -> None:
    (d / "images").mkdir(parents=True)
    manifest = [
        ["cam/image_array", "user/angle", "user/throttle", "user/mode"],
        ["image_array", "float", "float", "str"],
        {},
        {"created_at": 1700000000.0},
        {"paths": ["catalog_0.catalog"], "current_index": len(rows), "max_len": 1000, "deleted_indexes": deleted},
    ]
    (d / "manifest.json").write_text("\n".join(json.dumps(x) for x in manifest) + "\n")
    lines = []
    for i, row in enumerate(rows):
        name = f"{i}_cam_image_array_.jpg"
        cv2.imwrite(str(d / "images" / name), np.full((120, 160, 3), 40 * i, np.uint8))
        lines.append(
            json.dumps(
                {"_index": i, "_timestamp_ms": 1000 + 50 * i, "cam/image_array": name, "user/mode": "user", **row}
            )
        )
    (d / "catalog_0.catalog").write_text("".join(ln + "\r\n" for ln in lines))


def test_tub_v2_is_detected_and_mapped_onto_duty_ranges(tmp_path: Path) -> None:
    d = tmp_path / "tub"
    rows = [
        {"user/angle": -1.0, "user/throttle": 0.0},
        {"user/angle": 0.0, "user/throttle": 1.0},
        {"user/angle": 0.5, "user/throttle": 0.5},
        {"user/angle": 1.0, "user/throttle": -0.5},
    ]
    _write_tub(d, rows, deleted=[2])
    assert detect_format(d) == "tub_v2"
    records = read_dataset(d)
    assert [r.steering_duty for r in records] == pytest.approx([10.0, 15.0, 20.0])
    assert [r.throttle_duty for r in records] == pytest.approx([15.58, 15.70, 15.58])
    assert [r.time_s for r in records] == pytest.approx([1.0, 1.05, 1.15])
    assert all(r.speed_mps is None for r in records)
    assert load_image(records[1]).shape == (120, 160, 3)


def test_tub_missing_key_names_the_catalog_line(tmp_path: Path) -> None:
    d = tmp_path / "tub"
    _write_tub(d, [{"user/angle": 0.0, "user/throttle": 0.2}, {"user/angle": 0.1}], deleted=[])
    with pytest.raises(UserError, match=r"catalog_0\.catalog:2: missing key 'user/throttle'"):
        read_dataset(d)


def _small_dataset(d: Path, n: int = 3) -> None:
    with DatasetRecorder(d) as rec:
        for i in range(n):
            rec.write(np.zeros((240, 320, 3), np.uint8), 15.0, 15.6, 0.2, i / 30.0)


def test_missing_image_is_a_user_error(tmp_path: Path) -> None:
    d = tmp_path / "ds"
    _small_dataset(d)
    (d / "images" / "000001.jpg").unlink()
    with pytest.raises(UserError, match=r"000001\.jpg: image file missing"):
        read_dataset(d)


def test_bad_json_in_the_middle_is_a_user_error(tmp_path: Path) -> None:
    d = tmp_path / "ds"
    _small_dataset(d)
    lines = (d / "records.jsonl").read_text().splitlines(keepends=True)
    lines[1] = "{not json\n"
    (d / "records.jsonl").write_text("".join(lines))
    with pytest.raises(UserError, match=r"records\.jsonl:2: bad JSON"):
        read_dataset(d)


def test_missing_key_is_a_user_error(tmp_path: Path) -> None:
    d = tmp_path / "ds"
    _small_dataset(d)
    lines = (d / "records.jsonl").read_text().splitlines(keepends=True)
    obj = json.loads(lines[0])
    del obj["steering_duty"]
    lines[0] = json.dumps(obj) + "\n"
    (d / "records.jsonl").write_text("".join(lines))
    with pytest.raises(UserError, match=r"records\.jsonl:1: missing key 'steering_duty'"):
        read_dataset(d)


def test_recorder_refuses_a_foreign_non_empty_dir(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="not a dataset"):
        DatasetRecorder(tmp_path)
    tub = tmp_path / "tub"
    _write_tub(tub, [{"user/angle": 0.0, "user/throttle": 0.2}], deleted=[])
    with pytest.raises(UserError, match="not a deepnncar-dataset manifest"):
        DatasetRecorder(tub)


def test_no_manifest_is_a_user_error(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="does not exist"):
        read_dataset(tmp_path / "nope")
    (tmp_path / "x").mkdir()
    with pytest.raises(UserError, match=r"no manifest\.json"):
        read_dataset(tmp_path / "x")
