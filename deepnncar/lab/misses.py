"""Which actor and which wait caused each missed deadline of a run, from the DMA's traces (scripts/soak.py).

The run's report counts a missed deadline the way `deepnncar.runtime.run_stats.RunStats` does: a trace whose
`missed` list is not empty (a controller's or the RL agent's reply did not come within its deadline), and every
label with no trace at all (the DMA's `mba.tick` request got no fresh sample within `tick_deadline_s`). This module
explains each one from the traces around it:

- a reply miss names the actor (`cv`, `lec`, `rl`), the wait (`cv.steer`/`lec.steer` under
  `controller_deadline_s`, `rl.decide` under `rl_deadline_s`), how long the DMA's cycle took (t_sent - t_sample)
  and that actor's reply latency in the neighbouring cycles (a slow actor, or all of them slow at once: contention);
- a tick miss names the wait (`mba.tick` under `tick_deadline_s`) and, from the frames the next cycle used, whether
  no new frame had been captured (camera/world side: the frame was never made) or a frame was there and the MBA or
  the DMA did not get it across in time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from deepnncar.config import RuntimeParams

NEIGHBOURS = 5  # cycles either side whose reply latencies are quoted with a miss
REPLY_TIME_FIELD = {"cv": "t_cv", "lec": "t_lec", "rl": "t_rl"}
WAIT = {"cv": "cv.steer", "lec": "lec.steer", "rl": "rl.decide"}


@dataclass
class Miss:
    label: int
    kind: str  # "reply" (a controller/RL reply missed) | "tick" (no sample: the label has no trace)
    actors: list[str]  # whose reply (or whose frame) was late
    wait: str  # the DMA's wait that ran out, with its deadline
    t_tick: float | None  # the DMA's tick of this label (reply) or of the last traced label before the gap (tick)
    detail: dict[str, Any] = field(default_factory=dict)
    cause: str = ""

    def row(self) -> dict[str, Any]:
        return asdict(self)


def _latency_ms(trace: dict[str, Any], actor: str) -> float | None:
    t = trace.get(REPLY_TIME_FIELD[actor])
    return None if t is None else round((t - trace["t_sample"]) * 1000.0, 1)


def _reply_miss(traces: Sequence[dict[str, Any]], i: int, rt: RuntimeParams) -> Miss:
    f = traces[i]
    around = [*traces[max(0, i - NEIGHBOURS) : i], *traces[i + 1 : i + 1 + NEIGHBOURS]]
    actors = list(f["missed"])
    deadlines = {a: (rt.rl_deadline_s if a == "rl" else rt.controller_deadline_s) for a in actors}
    detail: dict[str, Any] = {
        "cycle_ms": round((f["t_sent"] - f["t_sample"]) * 1000.0, 1),
        "replied_ms": {a: _latency_ms(f, a) for a in REPLY_TIME_FIELD if f.get(REPLY_TIME_FIELD[a]) is not None},
        "neighbour_latency_ms": {
            a: [lat for t in around if (lat := _latency_ms(t, a)) is not None] for a in (*actors, "cv", "lec")
        },
        "source": f["source"],
    }
    # the controllers are asked together: if the one that answered was itself slow, the whole machine was slow
    others = [ms for ms in detail["replied_ms"].values() if ms is not None]
    slow_all = bool(others) and max(others) > 0.5 * 1000.0 * rt.controller_deadline_s
    lates = []
    for a in actors:
        usual = sorted(detail["neighbour_latency_ms"].get(a) or [0.0])
        lates.append(f"{a} usually {usual[len(usual) // 2]:.0f} ms")
    cause = (
        f"{'/'.join(actors)} did not reply within {', '.join(f'{deadlines[a] * 1000:.0f} ms' for a in actors)} "
        f"({'; '.join(lates)})" + ("; the controller that did reply was slow too (CPU contention)" if slow_all else "")
    )
    wait = ", ".join(f"{WAIT[a]} ({deadlines[a] * 1000:.0f} ms)" for a in actors)
    return Miss(int(f["label"]), "reply", actors, wait, f["t_tick"], detail, cause)


def _tick_misses(prev: dict[str, Any], nxt: dict[str, Any], rt: RuntimeParams, frame_period_s: float) -> list[Miss]:
    """The labels between two traced cycles: each was a tick the MBA could not answer with a fresh frame."""
    gap_s = nxt["t_tick"] - prev["t_sent"]
    capture_gap_s = nxt["t_capture"] - prev["t_capture"]
    new_frames = int(nxt["frame_id"]) - int(prev["frame_id"])
    # the next cycle's frame was captured within the gap, yet no tick got a frame: it was there but not delivered
    captured_in_gap = nxt["t_capture"] < nxt["t_tick"] - frame_period_s
    no_frame = capture_gap_s > 2.0 * frame_period_s + rt.tick_deadline_s * 0.5
    if no_frame:
        actors, cause = (
            ["camera", "world"],
            (
                f"no new frame for {capture_gap_s * 1000:.0f} ms (frame period {frame_period_s * 1000:.0f} ms): "
                "the simulated camera did not capture in time"
            ),
        )
    elif captured_in_gap:
        actors, cause = ["mba"], "a fresh frame existed but the MBA's reply did not reach the DMA in time"
    else:
        actors, cause = ["mba", "dma"], f"the cycle stalled {gap_s * 1000:.0f} ms (frames kept coming)"
    detail = {
        "gap_ms": round(gap_s * 1000.0, 1),
        "capture_gap_ms": round(capture_gap_s * 1000.0, 1),
        "frames_between": new_frames,
        "labels": [int(prev["label"]) + 1, int(nxt["label"]) - 1],
    }
    wait = f"mba.tick ({rt.tick_deadline_s * 1000:.0f} ms)"
    return [
        Miss(label, "tick", actors, wait, prev["t_tick"], detail, cause)
        for label in range(int(prev["label"]) + 1, int(nxt["label"]))
    ]


def attribute(
    traces: Sequence[dict[str, Any]], rt: RuntimeParams, frame_period_s: float, start: int = 0, stop: int | None = None
) -> list[Miss]:
    """Every missed deadline of traces[start:stop] (dma.trace fields, in arrival order), explained; the traces
    around that range give the context. Counted as RunStats counts them: a label jump is a tick miss per skipped
    label; a lower label (a restarted DMA counts from 1) is no miss."""
    out: list[Miss] = []
    for i in range(start, len(traces) if stop is None else stop):
        f = traces[i]
        if i and int(f["label"]) > int(traces[i - 1]["label"]) + 1:
            out.extend(_tick_misses(traces[i - 1], f, rt, frame_period_s))
        if f["missed"]:
            out.append(_reply_miss(traces, i, rt))
    return out


def summary(misses: Sequence[Miss]) -> dict[str, Any]:
    by_actor: dict[str, int] = {}
    by_wait: dict[str, int] = {}
    for m in misses:
        key = "/".join(m.actors)
        by_actor[key] = by_actor.get(key, 0) + 1
        by_wait[m.wait] = by_wait.get(m.wait, 0) + 1
    return {"total": len(misses), "by_actor": by_actor, "by_wait": by_wait}
