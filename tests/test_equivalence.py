"""The cycle makes the same decisions through either Controllers port, for every strategy.

In one process: the controller actors' own main() in threads on a private runtime directory, answering the cycle
over BusControllers, and the same cycle over LocalControllers, on the same frames. Across processes: a real
`deepnncar up` run drives the cycle over the bus (BusControllers: the controller actors in their own
processes) and records every labelled sample the message buffer sent and every cycle the DMA traced. Replaying the
samples through the same Cycle over LocalControllers, with the replies the bus missed missing here too, must give
the traced decisions, cycle by cycle from the first: the strategies keep state (FW's speed steps, DW's agent and
held weights), so the replay skips none."""

from __future__ import annotations

import importlib
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from msgspec.structs import astuple
from stack_helpers import run_up

from deepnncar.actors.base import ActorContext
from deepnncar.actuation import limit_command
from deepnncar.build import build_cycle, build_world, load_agent
from deepnncar.config import Config, load_config
from deepnncar.cycle import Controllers, Cycle, Sample, Steer
from deepnncar.decision import CvOutput, RlOutput
from deepnncar.messages import FrameMsg
from deepnncar.messages import Sample as MsgSample
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.frames import FrameRing
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir
from deepnncar.run_log import read_run_log
from deepnncar.runtime.bus_controllers import BusControllers
from deepnncar.runtime.process_config import ACTORS_BY_NAME
from deepnncar.strategies import make_strategy, needed_controllers

STRATEGIES = ["cv", "lec", "simplex", "fw", "dw"]


@pytest.fixture
def controller_actors(request: pytest.FixtureRequest) -> Iterator[tuple[Config, Path]]:
    """The strategy's controller actors (cv, lec, rl) running their main() in threads, with deadlines long enough
    that no reply misses on a loaded machine."""
    cfg = load_config(
        overrides={
            "run.strategy": request.param,
            "run.speed_mps": 0.45,
            "runtime.controller_deadline_s": 5.0,
            "runtime.rl_deadline_s": 5.0,
        }
    )
    runtime_dir = create_runtime_dir()
    contexts, threads = [], []
    for name in sorted(needed_controllers(request.param)):
        log = logging.getLogger(f"test.{name}")
        ctx = ActorContext(name, cfg, runtime_dir, Bus(runtime_dir, name, log), log)
        main = importlib.import_module(f"deepnncar.actors.{ACTORS_BY_NAME[name].module}").main
        contexts.append(ctx)
        threads.append(threading.Thread(target=main, args=(ctx,), daemon=True))
        threads[-1].start()
    yield cfg, runtime_dir
    for ctx in contexts:
        ctx.stopping = True
    for thread, ctx in zip(threads, contexts, strict=True):
        thread.join(10.0)
        ctx.bus.close()
    remove_runtime_dir(runtime_dir)


def publish_sample(samples: Any, ring: FrameRing, label: int, image: Any, speed_mps: float) -> FrameMsg:
    """What the camera and the message buffer do for label L: the frame into the ring, where it is on the bus (and
    in the tick reply the DMA gets, returned)."""
    now = time.monotonic()
    slot = ring.write(label, image)
    samples.send(
        MsgSample(
            label=label,
            frame_id=label,
            speed_mps=speed_mps,
            t_capture=now,
            t_published=now,
            ring=ring.ring_id,
            slot=slot,
        )
    )
    return FrameMsg(ring=ring.ring_id, slot=slot, frame_id=label, t_capture=now)


@pytest.mark.parametrize("controller_actors", STRATEGIES, indirect=True)
def test_bus_port_gives_the_in_process_commands(controller_actors: tuple[Config, Path]) -> None:
    """The same frames and speeds through Cycle over BusControllers and Cycle over LocalControllers, each with its
    own strategy (and, for dw, its own agent loaded as the RL actor loads it), while the car drives on the
    in-process commands: the same outputs, no misses, the same command every cycle."""
    cfg, runtime_dir = controller_actors
    needs = needed_controllers(cfg.run.strategy)
    mba, dma = Bus(runtime_dir, "mba"), Bus(runtime_dir, "dma")
    samples = mba.publisher("mba.sample")
    dims = cfg.image_dims()
    ring = FrameRing(runtime_dir, (dims["camera_height"], dims["camera_width"], 3), cfg.runtime.frame_slots)
    port = BusControllers(dma, cfg, needs, runtime_dir, logging.getLogger("test.dma"))
    local = build_cycle(cfg, agent=load_agent(cfg, learning=cfg.rl.learning, seed=cfg.run.seed))
    over_bus = Cycle(make_strategy(cfg), port, local.speed_pwm, needs)
    world = build_world(cfg)
    world.apply_pwm(cfg.actuation.neutral_steering_duty, local.speed_pwm)
    try:
        image, ready, give_up = world.render(), False, time.monotonic() + 60.0
        port.deadline_s = 0.1
        rl_join, port.rl_join = port.rl_join, None  # the warm-up asks the controllers only: the agent stays as loaded
        while not ready and time.monotonic() < give_up:  # a subscriber misses what was sent before it joined
            frame = publish_sample(samples, ring, 1, image, 0.0)
            first = port.steer(1, Sample(0.0, frame=frame), local.speed_pwm, "lec" in needs)
            ready = first.cv is not None and (first.theta_lec is not None or "lec" not in needs)
        assert ready, "the controller actors never answered"
        port.deadline_s, port.rl_join = cfg.runtime.controller_deadline_s, rl_join
        time.sleep(0.5)  # the RL actor's subscriptions to cv.out / lec.out retry their connect every 100 ms
        steering_seen = set()
        for label in range(2, 152):
            image, speed = world.render(), min(world.truth().speed_mps, 10.0)
            frame = publish_sample(samples, ring, label, image, speed)
            cmd, trace = over_bus.step(label, Sample(speed, frame=frame))
            expected, expected_trace = local.step(label, Sample(speed, image))
            where = f"{cfg.run.strategy} label {label}"
            assert trace.missed == expected_trace.missed == (), where
            assert trace.outputs.cv == expected_trace.outputs.cv, where
            if "lec" in needs:
                assert trace.outputs.theta_lec == pytest.approx(expected_trace.outputs.theta_lec, abs=1e-6), where
            assert (trace.outputs.rl is None) == (expected_trace.outputs.rl is None), where
            assert (cmd.stop, cmd.source) == (expected.stop, expected.source), where
            assert astuple(cmd)[:4] == pytest.approx(astuple(expected)[:4]), where  # duties and weights
            steering_seen.add(cmd.steering_duty)
            act = limit_command(cfg.actuation, cmd.steering_duty, cmd.throttle_duty)
            world.apply_pwm(act.steering_duty, cfg.actuation.neutral_throttle_duty if cmd.stop else act.throttle_duty)
            world.step(0.1)  # about the cycle's period on the car
        assert len(steering_seen) >= 2, "the car should have steered, not only gone straight"
    finally:
        dma.close()
        mba.close()
        ring.close()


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


@pytest.mark.stack
@pytest.mark.parametrize("strategy", STRATEGIES)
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
