"""The cycle makes the same decisions through either Controllers port, for every strategy.

A real `deepnncar up` run drives the cycle over the bus (BusControllers: the controller actors in their own
processes) and records every labelled sample the message buffer sent and every cycle the DMA traced. Replaying the
samples through the same Cycle over LocalControllers, with the replies the bus missed missing here too, must give
the traced decisions, cycle by cycle from the first: the strategies keep state (FW's speed steps, DW's agent and
held weights), so the replay skips none."""

from __future__ import annotations

from pathlib import Path

import pytest
from stack_helpers import run_up

from deepnncar.build import build_cycle
from deepnncar.config import load_config
from deepnncar.cycle import Controllers, Sample, Steer
from deepnncar.decision import CvOutput, RlOutput
from deepnncar.runtime.recording import read_run_log

pytestmark = pytest.mark.stack


def record_run(folder: Path, strategy: str, seconds: float) -> Path:
    log = folder / "run.log"
    result = run_up(
        folder, "--strategy", strategy, "--speed", "0.45", "--duration", str(seconds), "--record", str(log), timeout=180
    )
    assert result.returncode == 0, result.stderr
    return log


class MissedAsOnTheBus:
    """The in-process port with this cycle's missed replies missing (a reply that came late was still computed: the
    RL agent's state moved on even though the DMA did not use its answer)."""

    def __init__(self, local: Controllers) -> None:
        self.local = local
        self.missed: list[str] = []

    def steer(self, label: int, sample: Sample, speed_pwm: float, lec: bool) -> Steer:
        out = self.local.steer(label, sample, speed_pwm, lec)
        return Steer(None if "cv" in self.missed else out.cv, None if "lec" in self.missed else out.theta_lec)

    def weights(self, label: int, sample: Sample, theta_lec: float, cv: CvOutput) -> RlOutput | None:
        decided = self.local.weights(label, sample, theta_lec, cv)
        return None if "rl" in self.missed else decided


@pytest.mark.parametrize("strategy", ["cv", "lec", "simplex", "fw", "dw"])
def test_bus_and_in_process_controllers_agree(short_tmp: Path, strategy: str) -> None:
    samples, traces = read_run_log(record_run(short_tmp, strategy, 25))
    labels = sorted(traces)
    assert len(labels) > 50, f"only {len(labels)} cycles recorded"
    # the DMA decides (and the strategy's state moves) exactly on traced labels: the labels before the first trace
    # and the gaps are ticks that got no sample in time. A trace lost on its way to the recorder would show up as a
    # mismatch from that label on, not pass unnoticed.
    missing = [label for label in labels if label not in samples]
    assert missing == [], f"traced cycles without their recorded sample: {missing[:10]}"
    cfg = load_config(overrides={"run.strategy": strategy, "run.speed_mps": 0.45})
    cycle = build_cycle(cfg)  # its first nu is the set speed, what the DMA sends the LEC before any command
    port = MissedAsOnTheBus(cycle.controllers)
    cycle.controllers = port
    weights_seen: set[tuple[float, float]] = set()
    steering_seen: set[float] = set()
    lec_steered = 0
    for label in labels:
        trace, sample = traces[label], samples[label]
        port.missed = trace["missed"]
        cmd, replayed = cycle.step(label, Sample(sample.fields["speed_mps"], sample.image))
        outputs = replayed.outputs
        where = f"{strategy} label {label} (missed {trace['missed']})"
        assert list(replayed.missed) == trace["missed"], where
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
        assert cmd.source == trace["source"] and cmd.stop == (trace["source"] == "stop"), where
        weights_seen.add((cmd.w_lec, cmd.w_cv))
        steering_seen.add(cmd.steering_duty)
    assert len(steering_seen) >= 2, "the run should have steered, not only gone straight"
    if strategy != "cv":
        assert lec_steered > 0.5 * len(labels), "the LEC should have answered most cycles"
    if strategy == "dw":
        assert len(weights_seen) >= 2, "the RL agent should have moved the weights"
