"""Per-hop breakdown of frame->actuation from probe.py's stamps (docs/results.md, issue 13, "Fifth pass").

`python hops.py HOPLOG_DIR [--skip-s 3]` prints one JSON object: p50 / p90 (ms) of each hop, cycles joined by label
(dma, mba, controllers, gpio) and by the frame's capture stamp (world, camera). The stamps are CLOCK_MONOTONIC, which
all processes share."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from statistics import median
from typing import Any


def load(d: Path) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(d.glob("*.jsonl")):
        actor = path.name.rsplit("-", 1)[0]
        rows = []
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a torn last line
        out.setdefault(actor, []).extend(rows)
    return out


def stats(xs: list[float]) -> dict[str, float | int | None]:
    xs = sorted(x * 1000.0 for x in xs)
    if not xs:
        return {"n": 0, "p50": None, "p90": None}
    return {"n": len(xs), "p50": round(median(xs), 3), "p90": round(xs[int(0.9 * (len(xs) - 1))], 3)}


def breakdown(logs: dict[str, list[dict[str, Any]]], skip_s: float) -> dict[str, Any]:
    dma = {r["label"]: r for r in logs.get("dma", [])}
    if not dma:
        return {}
    t_start = min(r["tt"] for r in dma.values()) + skip_s
    mba = {r["label"]: r for r in logs.get("mba", [])}
    gpio = {r["label"]: r for r in logs.get("gpio", [])}
    ctl = {name: {r["label"]: r for r in logs.get(name, [])} for name in ("cv", "lec")}
    cam = {round(r["tc"], 6): r for r in logs.get("camera", [])}
    world_by_end = {round(r["t1"], 6): r for r in logs.get("world", [])}
    world_by_start = {round(r["t0"], 6): r for r in logs.get("world", [])}
    hops: dict[str, list[float]] = {}

    def add(name: str, value: float | None) -> None:
        if value is not None:
            hops.setdefault(name, []).append(value)

    for label, d in dma.items():
        m, g = mba.get(label), gpio.get(label)
        if d["tt"] < t_start or m is None or g is None:
            continue
        c = cam.get(round(m["tc"], 6))
        w = world_by_start.get(round(m["tc"], 6)) or world_by_end.get(round(m["tc"], 6))
        if w is not None:
            add("world: render (frame's world time -> image ready)", w["t1"] - w["t0"])
            add("world: send the image (world.camera)", w["t2"] - w["t1"])
        if c is not None and w is not None:
            add("world sent -> camera has the frame", c["tin"] - w["t2"])
        if c is not None:
            add("camera: ring write", c["tw"] - c["tin"])
            add("camera: publish (camera.image)", c["tp"] - c["tw"])
            add("camera published -> mba woke", m["woke"] - c["tp"])
        add("mba: woke -> sample published", m["tp"] - m["woke"])
        add("mba published -> dma has the tick reply", d["tin"] - m["tp"])
        add("dma: tick reply -> steer requests sent", d["treq"] - d["tin"] if d.get("treq") else None)
        for name, rows in ctl.items():
            r = rows.get(label)
            if r is not None and d.get("treq"):
                add(f"dma sent -> {name} has the request", r["tin"] - d["treq"])
                add(f"{name}: compute + reply sent", r["tr"] - r["tin"])
        add("dma: requests sent -> all controller replies in", d["tctl"] - d["treq"] if d.get("tctl") else None)
        add("dma: controller replies -> rl reply in", d["trl"] - d["tctl"] if d.get("trl") and d.get("tctl") else None)
        add("dma: cycle step -> command sent", d["ts"] - d["tstep"])
        add("dma sent -> gpio applied", g["ta"] - d["ts"])
        add("T_R (mba published -> command sent)", d["ts"] - m["tp"])
        add("f->a, report's definition (t_capture -> applied)", g["ta"] - m["tc"])
        if w is not None:
            add("render start -> applied", g["ta"] - w["t0"])
            add("render end -> applied", g["ta"] - w["t1"])
        add("tick -> frame's capture stamp (the cycle waits for the frame)", m["tc"] - d["tt"])
    out: dict[str, Any] = {name: stats(v) for name, v in hops.items()}
    out["gc"] = gc_per_actor(logs)
    return out


def gc_per_actor(logs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Python's garbage collections in each probed actor over the run: per stamped cycle, and the longest."""
    out: dict[str, Any] = {}
    for actor, rows in logs.items():
        rows = [r for r in rows if "gc_n" in r]
        if len(rows) < 2:
            continue
        first, last, n = rows[0], rows[-1], len(rows) - 1
        out[actor] = {
            "collections_per_cycle": round((last["gc_n"] - first["gc_n"]) / n, 3),
            "gc_ms_per_cycle": round(1000.0 * (last["gc_s"] - first["gc_s"]) / n, 4),
            "longest_ms": round(1000.0 * last["gc_max"], 3),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("hoplog", type=Path)
    ap.add_argument("--skip-s", type=float, default=3.0, help="start-up excluded")
    args = ap.parse_args()
    print(json.dumps(breakdown(load(args.hoplog), args.skip_s), indent=1))


if __name__ == "__main__":
    main()
