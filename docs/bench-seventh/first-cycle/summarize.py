"""First cycles of the 150-cycle dw runs: per run the first cycle's T_R, frames skipped and where, missed deadlines."""

import glob
import json
import os
import statistics
import sys
from pathlib import Path

d = sys.argv[1]
out = {"runs": [], "sides": {}}
for p in sorted(glob.glob(os.path.join(d, "[AC]-r*.json"))):
    r = json.loads(Path(p).read_text())
    side, rnd = os.path.basename(p)[0], int(os.path.basename(p)[3:-5])
    tr = r["pipeline_time_ms_samples"]
    st = r["startup_t"]
    late = r["late_cycles"]
    first_skip = [c for c in late if c["kind"] == "skip" and c["t"] - st["first_sample_t"] < 0.5]
    out["runs"].append(
        dict(
            side=side,
            round=rnd,
            first_t_r_ms=tr[0],
            second_t_r_ms=tr[1],
            median_t_r_ms=statistics.median(tr),
            skipped=r["frames_skipped"],
            missed=r["missed_deadlines"],
            first_cycle_skip=sum(c["n"] for c in first_skip),
            late=[(c["kind"], c["n"], c["t_r_ms"], round(c["t"] - st["first_sample_t"], 3)) for c in late[:4]],
            first_actuation_s=r["first_actuation_s"],
        )
    )
for side in "AC":
    rs = [x for x in out["runs"] if x["side"] == side]
    if rs:
        out["sides"][side] = {
            "runs": len(rs),
            "first_t_r_ms_median": statistics.median(x["first_t_r_ms"] for x in rs),
            "first_t_r_ms": sorted(round(x["first_t_r_ms"], 1) for x in rs),
            "runs_with_a_first_cycle_skip": sum(x["first_cycle_skip"] > 0 for x in rs),
            "skipped_total": sum(x["skipped"] for x in rs),
            "missed_total": sum(x["missed"] for x in rs),
        }
Path(os.path.join(d, "summary.json")).write_text(json.dumps(out, indent=1))
for x in out["runs"]:
    print(x)
for s, v in out["sides"].items():
    print(s, v)
