"""The actor stack and the in-process (lockstep) pipeline make the same decisions on the same frames.

A real `deepnncar up` run records every labelled sample the message buffer sent and every cycle the DMA traced;
replaying the samples through the in-process Pipeline must give the traced decisions."""

from __future__ import annotations

from pathlib import Path

import pytest
from stack_helpers import run_up

from deepnncar.config import load_config
from deepnncar.runtime.build import build_pipeline
from deepnncar.runtime.recording import read_run_log

pytestmark = pytest.mark.stack


def record_run(folder: Path, strategy: str, seconds: float) -> Path:
    log = folder / "run.log"
    result = run_up(
        folder, "--strategy", strategy, "--speed", "0.45", "--duration", str(seconds), "--record", str(log), timeout=180
    )
    assert result.returncode == 0, result.stderr
    return log


def test_cv_stack_and_lockstep_pipeline_agree(short_tmp: Path) -> None:
    samples, traces = read_run_log(record_run(short_tmp, "cv", 15))
    common = sorted(set(samples) & set(traces))
    assert len(common) > 50, f"only {len(common)} cycles recorded"
    cfg = load_config(overrides={"run.strategy": "cv", "run.speed_mps": 0.45})
    pipeline = build_pipeline(cfg)
    steering_seen = set()
    for label in common:
        sample, trace = samples[label], traces[label]
        outputs, cmd = pipeline.cycle(label, sample.image, sample.fields["speed_mps"], trace["throttle_duty"])
        assert outputs.cv is not None
        assert (outputs.cv.theta_cv, outputs.cv.lane_count, outputs.cv.segment) == (
            trace["theta_cv"],
            trace["lane_count"],
            trace["segment"],
        ), f"label {label}"
        assert cmd.steering_duty == pytest.approx(trace["steering_duty"]) and cmd.stop == (trace["source"] == "stop")
        assert cmd.throttle_duty == pytest.approx(trace["throttle_duty"])
        steering_seen.add(cmd.steering_duty)
    assert len(steering_seen) >= 2, "the run should have steered, not only gone straight"
