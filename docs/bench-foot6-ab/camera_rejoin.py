"""kill -9 of one actor N times on a `deepnncar up --strategy dw` run of TREE, with the fault harness of this tree
(deepnncar/lab/faults.py): per kill the restart, the rejoin (fault -> the observer saw a driving command again), the
gap GPIO's watchdog saw between two commands, and the neutral if one came. For the reconnect A/B (docs/results.md,
issue 13): does ZMQ_RECONNECT_IVL 5 ms slow a camera's rejoin?

    PYTHONPATH=. .venv/bin/python docs/bench-foot6-ab/camera_rejoin.py --tree /tmp/foot6-A --actor camera \\
        --kills 8 --out docs/bench-foot6-ab/rejoin/camera-A.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from deepnncar.lab.faults import StackUnderTest


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tree", type=Path, required=True, help="the source tree whose `deepnncar up` runs")
    parser.add_argument("--actor", default="camera")
    parser.add_argument("--kills", type=int, default=8)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    rows = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="foot6-rejoin-") as tmp:
        stack = StackUnderTest(Path(tmp), "dw", duration_s=300, extra_env={"PYTHONPATH": str(args.tree)})
        try:
            stack.start()
            for i in range(args.kills):
                if not stack.wait_steady(timeout_s=20):
                    raise SystemExit(f"not steady before kill {i}")
                time.sleep(0.1 + 0.05 * i)  # a different moment of the cycle each time
                r = stack.kill(args.actor)
                rows.append(
                    {
                        "rejoin_s": r.rejoin_s,
                        "command_gap_s": r.command_gap_s,
                        "neutral_s": r.neutral_s,
                        "restarted": r.restarted,
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
            stack.wait_steady(timeout_s=20)
            stack.finish(early=True)
            stack.restart_times([])
        finally:
            stack.abort()
    out = {"tree": str(args.tree), "actor": args.actor, "load_before": load_before, "load_after": os.getloadavg()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**out, "kills": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
