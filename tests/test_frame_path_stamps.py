"""Where one frame's path is stamped, in which order its hops go and how the run report splits it (docs/results.md,
issue 13, "Fifth pass"): the simulated camera stamps a frame when its render is done, the message buffer answers
the DMA's tick before it publishes the recorder's copy of the sample, and the report's `frame_path_ms` takes each
leg from the messages' stamps. Fake clocks, fake sockets and made-up stamps: no timing asserted."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from deepnncar.actors.message_buffer import answer_tick
from deepnncar.actors.world import camera_frame
from deepnncar.messages import Actuation, Sample, TickReply, Trace
from deepnncar.runtime.run_stats import RunStats


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class RenderingWorld:
    """A world whose render takes `render_s` of the fake clock and remembers the age it was asked for."""

    def __init__(self, clock: FakeClock, render_s: float) -> None:
        self.clock, self.render_s = clock, render_s
        self.ages: list[float] = []

    def render(self, age_s: float) -> np.ndarray:
        self.ages.append(age_s)
        self.clock.t += self.render_s
        return np.full((240, 320, 3), 7, dtype=np.uint8)


def test_the_simulated_camera_stamps_a_frame_when_its_render_is_done() -> None:
    clock = FakeClock()
    world = RenderingWorld(clock, render_s=0.012)
    started = clock()
    msg = camera_frame(world, 0.25, 41, clock)  # type: ignore[arg-type]
    assert world.ages == [0.25]  # the frame-age model's age goes to the render unchanged
    assert msg.frame_id == 41
    assert msg.t_capture == started + 0.012  # the render's end, not its start
    assert int(msg.image[0, 0, 0]) == 7


class Recorder:
    """Stands in for the tick replier and the sample publisher, logging the order of what is sent."""

    def __init__(self, log: list[tuple[str, Any]], kind: str) -> None:
        self.log, self.kind = log, kind

    def reply(self, msg: Any) -> bool:
        self.log.append((self.kind, msg))
        return True

    def send(self, msg: Any) -> bool:
        self.log.append((self.kind, msg))
        return True


def test_the_message_buffer_answers_the_tick_before_publishing_the_sample() -> None:
    log: list[tuple[str, Any]] = []
    reply = TickReply(label=9, frame_id=3, speed_mps=0.4, t_capture=1.0, t_published=1.5, ring=77, slot=3)
    answer_tick(Recorder(log, "tick"), Recorder(log, "sample"), reply)  # type: ignore[arg-type]
    assert [kind for kind, _ in log] == ["tick", "sample"]
    tick_reply, sample = log[0][1], log[1][1]
    assert tick_reply is reply
    assert isinstance(sample, Sample)
    fields = ("label", "frame_id", "speed_mps", "t_capture", "t_published", "ring", "slot")
    assert {f: getattr(sample, f) for f in fields} == {f: getattr(reply, f) for f in fields}


def _trace(label: int, t0: float, **answers: float) -> Trace:
    return Trace(
        label=label,
        t_tick=t0 - 0.010,
        t_capture=t0,
        t_sample=t0 + 0.001,
        t_sent=t0 + 0.006,
        w_lec=0.5,
        w_cv=0.5,
        steering_duty=15.0,
        throttle_duty=15.5,
        speed_mps=0.3,
        source="dw",
        missed=[],
        frame_id=label,
        **answers,
    )


def _applied(label: int, t: float, reason: str = "command") -> Actuation:
    return Actuation(
        label=label, steering_duty=15.0, throttle_duty=15.5, neutral=reason != "command", reason=reason, t_applied=t
    )


def test_the_run_report_splits_a_frames_path_into_its_legs() -> None:
    stats = RunStats()
    for label, t0 in ((1, 10.0), (2, 10.0333)):
        stats.on_message(_trace(label, t0, t_cv=t0 + 0.003, t_lec=t0 + 0.004, t_rl=t0 + 0.005), 0.0)
        stats.on_message(_applied(label, t0 + 0.0065), 0.0)
    stats.on_message(_applied(2, 10.3, reason="watchdog"), 0.0)  # a neutral after the commands stopped
    path = stats.report(1.0)["frame_path_ms"]
    expected = {
        "frame_to_sample": 1.0,
        "sample_to_cv": 2.0,
        "sample_to_lec": 3.0,
        "sample_to_rl": 4.0,
        "last_answer_to_command": 1.0,
        "command_to_applied": 0.5,  # the watchdog's neutral is not the command's last hop
    }
    assert set(path) == set(expected)
    for leg, ms in expected.items():
        assert path[leg]["p50"] == pytest.approx(ms, abs=1e-6), leg


def test_a_cv_run_has_no_lec_or_rl_legs() -> None:
    stats = RunStats()
    stats.on_message(_trace(1, 5.0, t_cv=5.002), 0.0)
    stats.on_message(_applied(1, 5.007), 0.0)
    path = stats.report(1.0)["frame_path_ms"]
    assert path["sample_to_lec"]["p50"] is None and path["sample_to_rl"]["p50"] is None
    assert path["last_answer_to_command"]["p50"] == pytest.approx(4.0, abs=1e-6)  # t_sent - t_cv
    assert path["command_to_applied"]["p50"] == pytest.approx(1.0, abs=1e-6)
