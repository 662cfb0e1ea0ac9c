# ruff: noqa: E501  (the edits are lines of the instrumented files)
"""Per-hop stamps for one frame's path (docs/results.md, issue 13, "Fifth pass"): applied to a scratch copy of the
tree (never the repository's), it makes each actor on the path append CLOCK_MONOTONIC stamps to a JSON-lines file
in $DNC_HOPLOG. `python probe.py TREE` edits TREE in place; `hops.py` reads the files.

world: render start (the old t_capture), render end, sent; camera: frame in hand, ring written, published;
mba: woke, sample stamped t_published, tick answered and sample sent; dma: tick sent, tick reply in, steer requests sent, controllers' replies in, RL in,
command sent; cv/lec: request in, reply sent; gpio: command in, applied."""

from __future__ import annotations

import sys
from pathlib import Path

HELPER = """
import gc as _gc, json as _j, os as _o, time as _t
_FH = {}
_GC = {"n": 0, "s": 0.0, "max": 0.0, "t": 0.0}
def _gc_cb(phase, info):
    if phase == "start":
        _GC["t"] = _t.perf_counter()
    else:
        d = _t.perf_counter() - _GC["t"]
        _GC["n"] += 1; _GC["s"] += d; _GC["max"] = max(_GC["max"], d)
def hop(actor, **kv):
    d = _o.environ.get("DNC_HOPLOG")
    if not d:
        return
    fh = _FH.get(actor)
    if fh is None:
        fh = _FH[actor] = open(f"{d}/{actor}-{_o.getpid()}.jsonl", "a", buffering=1)
        _gc.callbacks.append(_gc_cb)  # Python's collections in this process from now on: count, time, longest
    fh.write(_j.dumps({**kv, "gc_n": _GC["n"], "gc_s": _GC["s"], "gc_max": _GC["max"]}) + "\\n")
"""

EDITS = {
    "actors/world.py": [
        (  # main: stamped with the render's start
            "            frames.send(ImageMsg(frame_id=frame_id, t_capture=now, image=world.render(ages.age_s())))",
            "            _img = world.render(ages.age_s()); _t1 = time.monotonic()\n"
            "            frames.send(ImageMsg(frame_id=frame_id, t_capture=now, image=_img))\n"
            "            from deepnncar._hop import hop; hop('world', t0=now, t1=_t1, t2=time.monotonic())",
        ),
        (  # branch foot5: camera_frame stamps with the render's end
            "            frames.send(camera_frame(world, ages.age_s(), frame_id, time.monotonic))",
            "            _msg = camera_frame(world, ages.age_s(), frame_id, time.monotonic); _t1 = _msg.t_capture\n"
            "            frames.send(_msg)\n"
            "            from deepnncar._hop import hop; hop('world', t0=now, t1=_t1, t2=time.monotonic())",
        ),
    ],
    "actors/camera.py": [
        (
            "                images.send(FrameMsg(ring=ring.ring_id, slot=slot, frame_id=frame_id, t_capture=t_capture))",
            "                _tw = time.monotonic()\n"
            "                images.send(FrameMsg(ring=ring.ring_id, slot=slot, frame_id=frame_id, t_capture=t_capture))\n"
            "                from deepnncar._hop import hop; hop('camera', tc=t_capture, tin=now, tw=_tw, tp=time.monotonic())",
        ),
    ],
    "actors/message_buffer.py": [
        (
            "            last_sent_capture = frame.t_capture\n",
            "            last_sent_capture = frame.t_capture\n"
            "            from deepnncar._hop import hop; hop('mba', label=reply.label, tc=reply.t_capture, woke=now, tp=reply.t_published, tr=time.monotonic())\n",
        ),
    ],
    "actors/decision_manager.py": [
        (
            "        cmd, trace = cycle.step(label, Sample(sample.speed_mps, frame=sample))",
            "        _tin = time.monotonic()\n"
            "        cmd, trace = cycle.step(label, Sample(sample.speed_mps, frame=sample))\n"
            "        _tstep = time.monotonic()",
        ),
        (
            "        t_sent = send_command(commands, label, cmd, t_tick)",
            "        t_sent = send_command(commands, label, cmd, t_tick)\n"
            "        from deepnncar._hop import hop; hop('dma', label=label, tt=t_tick, tin=_tin, treq=controllers._probe.get('treq'), "
            "tctl=controllers._probe.get('tctl'), trl=controllers._probe.get('trl'), tstep=_tstep, ts=t_sent)",
        ),
    ],
    "deepnncar/runtime/bus_controllers.py": [
        (
            "        replies = self.bus.request_all(asks, self.deadline_s)",
            "        self._probe = {'treq': request.t_request}\n"
            "        replies = self.bus.request_all(asks, self.deadline_s)\n"
            "        self._probe['tctl'] = time.monotonic()",
        ),
        (
            "            self.rl.served_locally()",
            "            self._probe['trl'] = time.monotonic()\n            self.rl.served_locally()",
        ),
    ],
    "actors/controller.py": [
        (
            "            reply = answer(frames, request, compute)",
            "            import time as _time; _tin = _time.monotonic()\n            reply = answer(frames, request, compute)",
        ),
        (
            "                requests.reply(reply)",
            "                requests.reply(reply)\n"
            "                from deepnncar._hop import hop; hop(ctx.name, label=request.label, tin=_tin, tr=_time.monotonic())",
        ),
    ],
    "actors/gpio.py": [
        (
            '                    apply(act, msg.label, "command", now)',
            '                    apply(act, msg.label, "command", now)\n'
            "                    from deepnncar._hop import hop; hop('gpio', label=msg.label, ts=msg.t_sent, ta=now)",
        ),
    ],
}


def main(tree: Path) -> None:
    (tree / "deepnncar" / "_hop.py").write_text(HELPER)
    for rel, edits in EDITS.items():
        path = tree / rel
        text = path.read_text()
        applied = 0
        for old, new in edits:
            if rel == "actors/world.py" and old not in text:
                continue  # one of the two world variants
            if text.count(old) != 1:
                raise SystemExit(f"{rel}: expected one {old!r}")
            text = text.replace(old, new)
            applied += 1
        if not applied:
            raise SystemExit(f"{rel}: nothing to instrument")
        path.write_text(text)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
