"""The frame age the paper's car's camera path gives each controller set, from the measured pipeline times.

Replays each column of data/real-car/pipeline.csv (T_R per cycle, measured on the real DeepNNCar,
scope-lab-vu/deep-nn-car) through the camera path of the authors' Autonomous.py (a camera thread, a one-slot queue,
OpenCV's 4 V4L2 driver buffers, the buffer actor holding one frame; deepnncar/sim/latency.py
capture_queue_frame_ages) and prints the age of the frame each cycle starts on, plus the exposure and USB transfer
(--base-s, docs/simulator.md "Latency"). Its data-collection mode (Webcam.py) read the camera in a loop and stamped
each frame, so its frames were only --base-s old.

Usage: python scripts/frame_queue_age.py [--buffers 4] [--base-s 0.05] [--no-buffer-actor] [--out J]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from deepnncar.paths import project_root
from deepnncar.sim.latency import capture_queue_frame_ages, load_pipeline_times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--buffers", type=int, default=4, help="V4L2 driver buffers (OpenCV's default 4)")
    ap.add_argument("--base-s", type=float, default=0.05, help="exposure (half of ~30 ms) + USB transfer (~33 ms)")
    ap.add_argument("--no-buffer-actor", action="store_true", help="the pipeline takes the queued frame at its tick")
    ap.add_argument("--out", type=Path, help="also write the figures as JSON here")
    a = ap.parse_args()
    columns = load_pipeline_times(project_root() / "data" / "real-car" / "pipeline.csv")
    out = {"buffers": a.buffers, "base_s": a.base_s, "buffer_actor": not a.no_buffer_actor, "columns": {}}
    print(f"{'column':10s} {'T_R mean':>9s} {'age mean':>9s} {'p10':>6s} {'p50':>6s} {'p90':>6s} {'p99':>6s}  (s)")
    for name, t_r_ms in columns.items():
        ages = capture_queue_frame_ages(t_r_ms / 1000.0, a.buffers, buffer_actor=not a.no_buffer_actor)[20:] + a.base_s
        q = np.percentile(ages, [10, 50, 90, 99])
        out["columns"][name] = {
            "t_r_mean_s": round(float(t_r_ms.mean()) / 1000.0, 4),
            "age_mean_s": round(float(ages.mean()), 4),
            **{f"age_p{p}_s": round(float(v), 4) for p, v in zip((10, 50, 90, 99), q, strict=True)},
        }
        print(f"{name:10s} {t_r_ms.mean() / 1000:9.3f} {ages.mean():9.3f} " + " ".join(f"{v:6.3f}" for v in q))
    if a.out:
        a.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
