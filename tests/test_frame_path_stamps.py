"""Where one frame's path is stamped and in which order its hops go (docs/results.md, issue 13, "Fifth pass"):
the simulated camera stamps a frame when its render is done, and the message buffer answers the DMA's tick
before it publishes the recorder's copy of the sample. Fake clocks and fake sockets: no timing asserted."""

from __future__ import annotations

from typing import Any

import numpy as np

from deepnncar.actors.message_buffer import answer_tick
from deepnncar.actors.world import camera_frame
from deepnncar.messages import Sample, TickReply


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
