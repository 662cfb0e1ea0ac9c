"""Wake-ups per cycle per actor (the probe's counts, written every 100 wake-ups, over the run's traced cycles)."""

import glob
import json
import os
import sys
from pathlib import Path

base = sys.argv[1]
out = {}
for d in sorted(glob.glob(os.path.join(base, "[AB]-r*"))):
    rep = json.loads(Path(os.path.join(d, "report.json")).read_text())
    pids = {str(v["pid"]) if isinstance(v, dict) and "pid" in v else None: k for k, v in rep.get("actors", {}).items()}
    cycles = rep["cycles"]
    row = {}
    for f in glob.glob(os.path.join(d, "[0-9]*.json")):
        c = json.loads(Path(f).read_text())
        sites = c["sites"]
        name = (
            "dma"
            if any("request_all" in s or s.startswith("wait:") for s in sites)
            else ("rl" if any("main" in s for s in sites) and any(k for k in sites) and c["wakes"] > 0 else "?")
        )
        row[os.path.basename(f)[:-5]] = {"wakes": c["wakes"], "sites": sites}
    out[os.path.basename(d)] = {"cycles": cycles, "processes": row}
Path(os.path.join(base, "summary.json")).write_text(json.dumps(out, indent=1))
for run, v in out.items():
    print(run, "cycles", v["cycles"])
    for pid, p in v["processes"].items():
        print("  ", pid, p["wakes"], p["sites"])
