"""The actor stack and the in-process (lockstep) pipeline make the same decisions on the same frames.

A real `deepnncar up` run records every labelled sample the message buffer sent and every cycle the DMA traced;
replaying the samples through the in-process Pipeline must give the traced decisions: for cv, and for the
strategies with the LEC (lec), a fixed blend (fw) and the RL agent's blend (dw)."""

from __future__ import annotations

from pathlib import Path

import pytest
from stack_helpers import run_up

from deepnncar.build import build_pipeline
from deepnncar.config import load_config
from deepnncar.decision import ControllerOutputs
from deepnncar.pipeline import Pipeline
from deepnncar.runtime.recording import RecordedSample, read_run_log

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
        outputs, cmd = pipeline.cycle(label, sample.image, sample.speed_mps, trace["throttle_duty"])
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


def replay_cycle(pipeline: Pipeline, label: int, sample: RecordedSample, missed: list[str], speed_pwm: float):
    """The pipeline's cycle on the recorded frame, with the replies the stack missed missing here too (a reply that
    came late was still computed: the RL agent's state moved on even though the DMA did not use its answer)."""
    image, speed_mps = sample.image, sample.speed_mps
    if not missed:
        return pipeline.cycle(label, image, speed_mps, speed_pwm)
    cv = None if "cv" in missed else pipeline.detector.steer(image)
    theta_lec = None
    if pipeline.lec is not None and "lec" not in missed:
        theta_lec = pipeline.lec.predict(image, speed_pwm)
    rl = None
    if pipeline.agent is not None and cv is not None and theta_lec is not None:
        decided = pipeline.agent.decide(theta_lec, cv.theta_cv, cv.lane_count)
        rl = None if "rl" in missed else decided
    outputs = ControllerOutputs(label=label, speed_mps=speed_mps, cv=cv, theta_lec=theta_lec, rl=rl)
    return outputs, pipeline.strategy.decide(outputs)


@pytest.mark.parametrize("strategy", ["lec", "fw", "dw"])
def test_lec_fw_dw_stack_and_lockstep_pipeline_agree(short_tmp: Path, strategy: str) -> None:
    """Every traced cycle, in order from the first: the strategies keep state (FW's speed steps, DW's agent and held
    weights), so the replay starts from the run's first decision and skips none."""
    samples, traces = read_run_log(record_run(short_tmp, strategy, 25))
    labels = sorted(traces)
    assert len(labels) > 50, f"only {len(labels)} cycles recorded"
    # the DMA decides (and the strategy's state moves) exactly on traced labels: the labels before the first trace
    # and the gaps are ticks that got no sample in time. A trace lost on its way to the recorder would show up as a
    # mismatch from that label on, not pass unnoticed.
    missing = [label for label in labels if label not in samples]
    assert missing == [], f"traced cycles without their recorded sample: {missing[:10]}"
    cfg = load_config(overrides={"run.strategy": strategy, "run.speed_mps": 0.45})
    pipeline = build_pipeline(cfg)
    speed_pwm = cfg.actuation.speed_to_duty(cfg.run.speed_mps)  # what the DMA sends the LEC before any command
    weights_seen: set[tuple[float, float]] = set()
    lec_steered = 0
    for label in labels:
        trace = traces[label]
        outputs, cmd = replay_cycle(pipeline, label, samples[label], trace["missed"], speed_pwm)
        where = f"{strategy} label {label} (missed {trace['missed']})"
        if outputs.cv is not None:
            assert (outputs.cv.theta_cv, outputs.cv.lane_count, outputs.cv.segment) == (
                trace["theta_cv"], trace["lane_count"], trace["segment"],
            ), where  # fmt: skip
        if trace.get("theta_lec") is not None:
            assert outputs.theta_lec == pytest.approx(trace["theta_lec"], abs=1e-6), where
            lec_steered += 1
        assert (cmd.w_lec, cmd.w_cv) == pytest.approx((trace["w_lec"], trace["w_cv"])), where
        assert cmd.steering_duty == pytest.approx(trace["steering_duty"]), where
        assert cmd.throttle_duty == pytest.approx(trace["throttle_duty"]), where
        assert cmd.source == trace["source"], where
        weights_seen.add((cmd.w_lec, cmd.w_cv))
        if not cmd.stop:
            speed_pwm = cmd.throttle_duty
    assert lec_steered > 0.5 * len(labels), "the LEC should have answered most cycles"
    if strategy == "dw":
        assert len(weights_seen) >= 2, "the RL agent should have moved the weights"
