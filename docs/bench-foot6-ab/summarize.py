"""The foot6 A/B's summary (docs/results.md, issue 13, "Sixth pass"): medians per side of the start-up phases
(startup-r1/, startup-r2/), the first cycles' skips and misses (first-cycles/) and the camera kills' rejoin (rejoin/).

    python3 docs/bench-foot6-ab/summarize.py > docs/bench-foot6-ab/summary.json
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).parent
PHASES = ("up_t", "zygote_launched_t", "checked_t", "supervisor_t", "first_capture_t", "first_actuation_t")


def median(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return round(statistics.median(xs), 3) if xs else None


def startup(side: str, folder: str) -> dict:
    rows = [json.loads(p.read_text())["rows"][0] for p in sorted((HERE / folder).glob(f"startup-{side}-*.json"))]
    out = {"runs": len(rows), "load_1min": [round(r["load_avg_before"][0], 1) for r in rows]}
    for key in PHASES:
        out[key] = median([r["phases_s"][key] for r in rows])
    out["world_start_to_first_frame_s"] = median(
        [r["phases_s"]["first_capture_t"] - r["phases_s"]["actor_started"]["world"] for r in rows]
    )
    return out


def first_cycles(side: str) -> dict:
    reps = [json.loads(p.read_text()) for p in sorted((HERE / "first-cycles").glob(f"up-{side}-*.json"))]
    return {
        "runs": len(reps),
        "frames_skipped": [r["frames_skipped"] for r in reps],
        "missed_deadlines": [r["missed_deadlines"] for r in reps],
        "late_cycles": [
            [{k: c.get(k) for k in ("kind", "n", "missed", "t_r_ms")} for c in r["late_cycles"]] for r in reps
        ],
        "first_actuation_s": median([r["first_actuation_s"] for r in reps]),
    }


def rejoin(side: str) -> dict:
    runs = [json.loads(p.read_text()) for p in sorted((HERE / "rejoin").glob(f"camera-{side}-*.json"))]
    kills = max((len(r["kills"]) for r in runs), default=0)
    return {
        "runs": len(runs),
        "rejoin_s_by_kill": [[round(r["kills"][i]["rejoin_s"], 3) for r in runs] for i in range(kills)],
        "neutral_s_max": max(k["neutral_s"] for r in runs for k in r["kills"] if k["neutral_s"] is not None),
    }


def lec_after_supervisor(side: str, folder: str) -> dict:
    """Medians, seconds after the supervisor's loop began: the LEC started and ready, the camera ready, the first
    actuation."""
    rows = [
        json.loads(p.read_text())["rows"][0]["phases_s"] for p in sorted((HERE / folder).glob(f"startup-{side}-*.json"))
    ]
    return {
        "lec_started": median([r["actor_started"]["lec"] - r["supervisor_t"] for r in rows]),
        "lec_ready": median([r["actor_ready"]["lec"] - r["supervisor_t"] for r in rows]),
        "camera_ready": median([r["actor_ready"]["camera"] - r["supervisor_t"] for r in rows]),
        "first_actuation": median([r["first_actuation_t"] - r["supervisor_t"] for r in rows]),
    }


def paired(folder: str, key: str) -> dict:
    """B - A per round (the two runs of a round ran back to back), and their median."""
    diffs = []
    for a_path in sorted((HERE / folder).glob("startup-A-*.json")):
        b_path = a_path.with_name(a_path.name.replace("-A-", "-B-"))
        a, b = (json.loads(p.read_text())["rows"][0]["phases_s"] for p in (a_path, b_path))
        diffs.append(round(b[key] - a[key], 3))
    return {"b_minus_a_s": diffs, "median_s": median(diffs)}


def bench(side: str) -> list[dict]:
    """Per `deepnncar bench --strategy dw` run (bench/): the table's figures and the frame path's p50 legs."""
    rows = []
    for path in sorted((HERE / "bench").glob(f"bench-{side}-*.json")):
        b = json.loads(path.read_text())
        dw = b["strategies"]["dw"]
        rows.append(
            {
                "run": path.stem,
                "load_1min_start_end": [b["machine"]["load_avg"][0], b["machine"]["load_avg_end"][0]],
                "t_r_p50_ms": dw["pipeline_ms"]["p50"],
                "inprocess_t_r_p50_ms": b["inprocess"]["dw"]["pipeline_ms"]["p50"],
                "f2a_p50_ms": dw["frame_to_actuation_ms"]["p50"],
                "cycles": dw["cycles"],
                "skipped": dw["frames_skipped"],
                "missed": dw["missed_deadlines"],
                "first_actuation_s": round(dw["startup_s"], 3),
                "cpu_stack_ms": round(b["cpu_ratio"]["dw"]["stack_ms"], 2),
                "cpu_inprocess_ms": round(b["cpu_ratio"]["dw"]["inprocess_ms"], 2),
                "cpu_ratio": round(b["cpu_ratio"]["dw"]["ratio"], 2),
                "frame_path_p50_ms": {k: v["p50"] for k, v in dw["frame_path_ms"].items() if isinstance(v, dict)},
            }
        )
    return rows


def main() -> int:
    out: dict = {
        side: {
            "startup_round1": startup(side, "startup-r1"),
            "startup_round2": startup(side, "startup-r2"),
            "first_cycles": first_cycles(side),
            "camera_kills": rejoin(side),
            "bench_dw": bench(side),
        }
        for side in "AB"
    }
    # startup-order/: A = the branch before the LEC was started second, B = after; startup-r3/, r4/: A = main, B = after
    for folder in ("startup-order", "startup-r3", "startup-r4"):
        out[folder] = {side: startup(side, folder) for side in "AB"}
        out[folder]["lec_after_supervisor_s"] = {side: lec_after_supervisor(side, folder) for side in "AB"}
    out["paired"] = {
        f"{folder}/{key}": paired(folder, key)
        for folder in ("startup-r1", "startup-r2", "startup-order", "startup-r3", "startup-r4")
        for key in ("up_t", "checked_t", "first_capture_t", "first_actuation_t")
    }
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
