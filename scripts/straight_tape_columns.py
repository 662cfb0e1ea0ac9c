"""Where the two tapes of a straight cross the lane detector's 200x66 frame: the real car against the simulator.

Real: the white mask of the authors' straight-road screenshot (data/real-car/lane-detection-example.png, left column,
second window), resized to 200x66. Simulated: the glare-free frame on track 1's west straight at lateral offsets
--offsets, squashed the lane detector's way, grey >= 170 counted as tape. For each row it gives the mean column of
the tape on the left half and on the right half (None: no tape there), and for the simulated frames the lane
detector's answer with glare (deepnncar.lane_detection, the paper's settings).

Usage: python scripts/straight_tape_columns.py [--offsets -0.1,-0.05,0,0.05,0.1] [--set sim.render.KEY=V] [--out J]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from deepnncar.commands.common import parse_set
from deepnncar.config import load_config
from deepnncar.lab.camera_compare import Pose, pose_renderer
from deepnncar.lane_detection import LaneDetector
from deepnncar.paths import tracks_dir
from deepnncar.sim.render import Renderer
from deepnncar.sim.track import load_track

ROWS = (0, 6, 12, 20, 26, 32, 38, 44, 50, 56, 62)
MASK_WINDOW = (slice(77, 107), slice(41, 132))  # the straight example's mask window in the screenshot (px)
STRAIGHT_S_M = 2.08  # middle of track 1's longest straight (the west side)


def tape_columns(grey: np.ndarray, threshold: int) -> list[dict[str, int | None]]:
    out = []
    for r in ROWS:
        on = np.where(grey[r] >= threshold)[0]
        left, right = on[on < 100], on[on >= 100]
        out.append(
            {
                "row": r,
                "left": int(left.mean()) if len(left) else None,
                "right": int(right.mean()) if len(right) else None,
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--offsets", default="-0.1,-0.05,0,0.05,0.1", help="lateral offsets (m, + = left)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out")
    args = ap.parse_args()
    cfg = load_config(overrides=parse_set(args.set))
    repo = Path(__file__).resolve().parent.parent
    shot = cv2.imread(str(repo / "data/real-car/lane-detection-example.png"), cv2.IMREAD_GRAYSCALE)
    real_mask = cv2.resize(shot[MASK_WINDOW], (200, 66), interpolation=cv2.INTER_LINEAR)
    real = tape_columns(real_mask, 90)
    track = load_track(tracks_dir() / "track1.yaml")
    lit = Renderer(track, cfg.sim.render)
    bare = Renderer(track, cfg.sim.render.model_copy(update={"glare_gain": 0.0}))
    detector = LaneDetector(cfg.lane_detection)
    sims = []
    for off in (float(v) for v in args.offsets.split(",")):
        render = pose_renderer(track, Pose("track1", STRAIGHT_S_M, off, 0.0), lit, bare, cfg.sim.vehicle.wheelbase_m)
        rng = np.random.default_rng(0)
        grey = cv2.cvtColor(
            cv2.resize(render(False, 0.0, rng), (200, 66), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY
        )
        answer = detector.steer(render(True, 0.0, rng)).segment
        sims.append({"offset_m": off, "ld_answer": answer, "columns": tape_columns(grey, 170)})
    print("row  real(L,R)   " + "  ".join(f"sim {s['offset_m']:+.2f}" for s in sims))
    for i, r in enumerate(ROWS):
        cells = [f"{real[i]['left']},{real[i]['right']}"] + [
            f"{s['columns'][i]['left']},{s['columns'][i]['right']}" for s in sims
        ]
        print(f"{r:3d}  " + "  ".join(f"{c:>11}" for c in cells))
    print(
        "LD answer (paper settings, with glare): " + ", ".join(f"{s['offset_m']:+.2f} {s['ld_answer']}" for s in sims)
    )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"real": real, "sim": sims, "overrides": parse_set(args.set)}, fh, indent=1)


if __name__ == "__main__":
    main()
