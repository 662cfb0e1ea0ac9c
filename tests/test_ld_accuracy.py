"""Lane-detection accuracy vs ground truth: well-formed figures, and a biased detector is caught."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deepnncar.config import load_config, resolve_track
from deepnncar.decision import CvOutput
from deepnncar.lab.ld_accuracy import (
    FrameResult,
    classification_metrics,
    confusion,
    format_table,
    lane_detection_accuracy,
)


class AlwaysStraight:
    def steer(self, _image_bgr: np.ndarray) -> CvOutput:
        return CvOutput(theta_cv=15.0, lane_count=2, segment="straight", stop=False)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def result(cfg):
    return lane_detection_accuracy(cfg, [resolve_track("track1"), resolve_track("track3")], 120, seed=1)


def test_confusion_sums_to_frames(result):
    assert result["frames"] == 120
    for scheme in result["schemes"].values():
        assert sum(sum(row.values()) for row in scheme["confusion"].values()) == 120
    assert sum(sum(row.values()) for row in result["by_segment"].values()) == 120
    assert sum(per["frames"] for per in result["per_track"].values()) == 120
    assert set(result["per_track"]) == {"track1", "track3"}
    assert result["tracks"] == ["track1", "track3"]


def test_figures_are_percentages(result):
    for scheme in result["schemes"].values():
        assert 0.0 <= scheme["accuracy"] <= 100.0
        for cls in scheme["classes"].values():
            for key in ("precision", "recall", "f1"):
                v = cls[key]
                assert v is None or (0.0 <= v <= 100.0 and not math.isnan(v))


def test_table_prints_paper_beside_ours(result):
    text = format_table(result)
    assert "97.73" in text and "93.05" in text and "89.6" in text


def test_always_straight_has_zero_curved_recall(cfg):
    r = lane_detection_accuracy(cfg, [resolve_track("track1")], 60, seed=0, detector=AlwaysStraight())
    m = r["schemes"]["near_curve_straight"]
    assert m["classes"]["curved"]["support"] > 0  # track1 has curves in the first 2 s of a random start
    assert m["classes"]["curved"]["recall"] == 0.0
    assert m["classes"]["curved"]["precision"] is None  # it never says curved
    assert m["classes"]["straight"]["recall"] in (100.0, None)


def test_metrics_by_hand():
    frames = [
        FrameResult("t", "straight", None, "straight", None),
        FrameResult("t", "straight", None, "curved", "left"),
        FrameResult("t", "in_curve", "left", "curved", "left"),
        FrameResult("t", "in_curve", "left", "out", None),
        FrameResult("t", "near_curve", "right", "curved", "right"),
    ]
    m = classification_metrics(confusion(frames, "straight"))
    assert m["confusion"]["straight"] == {"straight": 1, "curved": 2, "out": 0}
    assert m["classes"]["straight"]["precision"] == pytest.approx(100.0)
    assert m["classes"]["straight"]["recall"] == pytest.approx(100.0 / 3)
    assert m["classes"]["curved"]["precision"] == pytest.approx(100.0 / 3)
    assert m["classes"]["curved"]["recall"] == pytest.approx(50.0)
    assert m["accuracy"] == pytest.approx(40.0)
    assert m["out_frames"] == 1
    m2 = classification_metrics(confusion(frames, "curved"))
    assert m2["accuracy"] == pytest.approx(60.0)
