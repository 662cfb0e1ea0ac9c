"""Summarise an A/B directory of `deepnncar bench` JSONs (A-rN.json, B-rN.json): per run and per side, the figures
issue 13's goals use, with their spread (min-max over the runs)."""

import glob
import json
import os
import statistics
import sys
from pathlib import Path

d = sys.argv[1]
rows = []
for p in sorted(glob.glob(os.path.join(d, "[AB]-r*.json"))):
    b = json.loads(Path(p).read_text())
    s = b["strategies"]
    side, r = os.path.basename(p)[0], os.path.basename(p)[3:-5]
    dw, lec = s["dw"], s["lec"]
    fp = dw["frame_path_ms"]
    row = dict(
        side=side,
        round=int(r),
        dw_tr=dw["pipeline_ms"]["p50"],
        lec_tr=lec["pipeline_ms"]["p50"],
        dw_over_lec=dw["pipeline_ms"]["p50"] / lec["pipeline_ms"]["p50"],
        dw_minus_lec=dw["pipeline_ms"]["p50"] - lec["pipeline_ms"]["p50"],
        mp_over_ip=dw["pipeline_ms"]["p50"] / b["inprocess"]["dw"]["pipeline_ms"]["p50"],
        ip_dw_tr=b["inprocess"]["dw"]["pipeline_ms"]["p50"],
        dw_fa=dw["frame_to_actuation_ms"]["p50"],
        fa_minus_ip_tr=dw["frame_to_actuation_ms"]["p50"] - b["inprocess"]["dw"]["pipeline_ms"]["p50"],
        lec_to_rl=(fp["sample_to_rl"]["p50"] or 0) - (fp["sample_to_lec"]["p50"] or 0),
        frame_to_sample=fp["frame_to_sample"]["p50"],
        sample_to_cv=fp["sample_to_cv"]["p50"],
        sample_to_lec=fp["sample_to_lec"]["p50"],
        last_to_cmd=fp["last_answer_to_command"]["p50"],
        cmd_to_applied=fp["command_to_applied"]["p50"],
        dw_stack_cpu=dw["cpu_ms"]["stack_ms"],
        dma_cpu=dw["cpu_ms"]["actors_ms"].get("dma"),
        rl_cpu=dw["cpu_ms"]["actors_ms"].get("rl"),
        cpu_ratio=b["cpu_ratio"]["dw"]["ratio"],
        skipped=dw["frames_skipped"],
        missed=dw["missed_deadlines"],
        cycles=dw["cycles"],
        load=b["machine"]["load_avg"][0],
        load_end=b["machine"]["load_avg_end"][0],
    )
    rows.append(row)
keys = [k for k in rows[0] if k not in ("side", "round")]
out = {"runs": rows, "sides": {}}
for side in "AB":
    rs = [r for r in rows if r["side"] == side]
    if not rs:
        continue
    out["sides"][side] = {
        k: {"median": statistics.median(r[k] for r in rs), "min": min(r[k] for r in rs), "max": max(r[k] for r in rs)}
        for k in keys
    }
pairs = {}
for r in sorted({x["round"] for x in rows}):
    a = [x for x in rows if x["round"] == r and x["side"] == "A"]
    bb = [x for x in rows if x["round"] == r and x["side"] == "B"]
    if a and bb:
        pairs[r] = {
            k: bb[0][k] - a[0][k]
            for k in (
                "dw_tr",
                "dw_over_lec",
                "dw_minus_lec",
                "mp_over_ip",
                "dw_fa",
                "lec_to_rl",
                "dma_cpu",
                "rl_cpu",
                "dw_stack_cpu",
            )
        }
out["paired_B_minus_A"] = pairs
Path(os.path.join(d, "summary.json")).write_text(json.dumps(out, indent=1))


def fmt(v):
    return f"{v:.3f}" if isinstance(v, float) else str(v)


print("side round " + " ".join(keys))
for r in rows:
    print(r["side"], r["round"], " ".join(f"{k}={fmt(r[k])}" for k in keys))
for side, v in out["sides"].items():
    print(side, " ".join(f"{k}={v[k]['median']:.3f}[{v[k]['min']:.3f},{v[k]['max']:.3f}]" for k in keys))
for r, p in pairs.items():
    print("pair", r, " ".join(f"{k}={fmt(v)}" for k, v in p.items()))
