"""The RL's share of DW's extra time, from the probe's stamps (RL: woke, drained, replied; DMA: the RL reply in hand,
sent), cycles 10+ of one 150-cycle `up --strategy dw` run; p25/p50/p75 in ms."""

import json
import sys
from pathlib import Path

d = sys.argv[1] if len(sys.argv) > 1 else "."
rl = json.loads(Path(f"{d}/rl.json").read_text())["probe"]
dma = json.loads(Path(f"{d}/dma.json").read_text())
by_rl_done = {}
rows = []
for tw, td, trep, got in rl[10:]:
    if len(got) < 2:
        continue
    last = max(got.values())
    rows.append(
        {"last_output_to_rl_woke": tw - last, "rl_woke_to_drained": td - tw, "rl_drained_to_replied": trep - td}
    )
dm = []
for _label, _t_sample, _t_steered, trl, tsent, r in dma[10:]:
    if "rl" in r and trl is not None:
        dm.append(
            {
                "rl_done_to_dma_has_it": trl - r["rl"],
                "dma_has_rl_to_command_sent": tsent - trl,
                "last_controller_to_rl_done": r["rl"] - max(r.get("cv", 0), r.get("lec", 0)),
            }
        )
out = {}
for rs in (rows, dm):
    for k in rs[0]:
        v = sorted(x[k] * 1000 for x in rs)
        n = len(v)
        out[k] = {"n": n, "p25": round(v[n // 4], 3), "p50": round(v[n // 2], 3), "p75": round(v[3 * n // 4], 3)}
Path(f"{d}/breakdown.json").write_text(json.dumps(out, indent=1))
for k, v in out.items():
    print(f"{k:32s} {v}")
