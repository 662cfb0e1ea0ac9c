"""Check that two versions of the simulator give the same results: the same frames, byte for byte, and the same
lockstep runs, record for record (used when the simulator is made faster: docs/simulator.md "Lockstep speed").

Usage:
  PYTHONPATH=OLD_SRC python scripts/sim_equivalence.py dump --out /tmp/old.npz [--quick]
  python scripts/sim_equivalence.py dump --out /tmp/new.npz [--quick]
  python scripts/sim_equivalence.py compare /tmp/old.npz /tmp/new.npz [--json docs/fit/speed-equivalence.json]

`dump` renders frames over many poses (every track file, speeds 0 and 0.65 m/s, with and without yaw, camera
configurations that switch the bumper, vignetting, glare, blur, noise, sharpening and the lens on and off) and runs
short lockstep runs (cv, lec, fw, dw; both frame-age models; fixed seeds), and stores every frame and every cycle's
record. `compare` reports, per case, whether the frames are identical (and the largest grey-level difference if not)
and whether the records are; it exits 1 when anything differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

RENDER_CASES: dict[str, dict[str, Any]] = {
    "default": {},
    "no_bumper": {"bumper_box_m": None},
    "no_vignette": {"vignette_sharpness": 0.0},
    "exposure_gain": {"exposure_gain": 1.3},
    "no_glare": {"glare_gain": 0.0},
    "strong_glare": {"glare_gain": 3.0, "glare_shininess": 37.5},
    "no_blur_noise_sharpen": {"exposure_s": 0.0, "noise_sigma": 0.0, "sharpen_amount": 0.0},
    "pinhole_odd_size": {"lens": "pinhole", "width": 203, "height": 147, "glare_downsample": 3},
    "odd_size_fractional_lobe": {"width": 211, "height": 157, "glare_downsample": 5, "glare_shininess": 61.3},
    "wall_in_view": {"mount_pitch_deg": 20.0, "wall_distance_m": 3.0},
}
TRACKS = ("track1", "track1-kidney", "track2", "track3")
MOTIONS = ((0.0, 0.0), (0.65, 0.0), (0.65, 0.9), (0.3, -1.7))  # (speed m/s, yaw rate rad/s)
RUNS = (  # (strategy, speed, track, frame_age_model, seed)
    ("cv", 0.65, "track1", "capture_queue", 0),
    ("lec", 0.45, "track1", "capture_queue", 1),
    ("dw", 0.55, "track3", "capture_queue", 2),
    ("fw", 0.45, "track1", "constant", 3),
    ("cv", 0.35, "track3", "constant", 4),
    ("dw", 0.65, "track1", "constant", 5),
)


def _poses(track: Any, count: int) -> list[tuple[float, float, float]]:
    """Rear-axle poses along the track, some off the centreline and turned, one far off the tarp."""
    poses = []
    rng = np.random.default_rng(7)
    for s in np.linspace(0.0, track.length_m, count, endpoint=False):
        x, y, heading = track.pose_at(float(s))
        off, turn = float(rng.uniform(-0.25, 0.25)), float(rng.uniform(-0.5, 0.5))
        poses.append((x - off * math.sin(heading), y + off * math.cos(heading), heading + turn))
    poses.append((-1.0, -1.0, 2.0))
    return poses


def dump_frames(quick: bool) -> tuple[dict[str, np.ndarray], list[str]]:
    from deepnncar.paths import tracks_dir
    from deepnncar.sim.params import RenderParams
    from deepnncar.sim.render import Renderer
    from deepnncar.sim.track import load_track

    frames: dict[str, np.ndarray] = {}
    names = []
    for track_name in TRACKS[:2] if quick else TRACKS:
        track = load_track(tracks_dir() / f"{track_name}.yaml")
        poses = _poses(track, 4 if quick else 12)
        for case, overrides in RENDER_CASES.items():
            renderer = Renderer(track, RenderParams(**overrides))
            rng = np.random.default_rng(11)
            for i, (x, y, heading) in enumerate(poses):
                for speed, yaw in MOTIONS:
                    name = f"frame/{track_name}/{case}/{i}/{speed}/{yaw}"
                    frames[name] = renderer.render(x, y, heading, speed, yaw, rng)
                    names.append(name)
    return frames, names


def _record_row(r: Any) -> list[float]:
    t = r.truth
    cmd = r.command
    return [
        r.t_s,
        r.label,
        t.time_s,
        t.x,
        t.y,
        t.heading,
        t.speed_mps,
        t.steering_deg,
        t.s,
        t.lateral_offset_m,
        t.laps,
        t.out_of_track,
        t.interventions,
        t.distance_m,
        t.temperature_c,
        cmd.steering_duty,
        cmd.throttle_duty,
        float(cmd.stop),
        r.pipeline_time_s,
    ]


def dump_runs(quick: bool) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from deepnncar.build import build_cycle, build_world, load_lec
    from deepnncar.config import load_config
    from deepnncar.lab.evaluation import RunSpec, metrics, run_config
    from deepnncar.lab.lockstep import build_lockstep

    base = load_config()
    lec = load_lec(base)
    arrays: dict[str, np.ndarray] = {}
    summaries: dict[str, Any] = {}
    for strategy, speed, track, model, seed in RUNS[:3] if quick else RUNS:
        cfg = run_config(base, RunSpec(strategy, speed, track, 1))
        world_p = cfg.sim.world.model_copy(update={"frame_age_model": model})
        cfg = cfg.model_copy(
            update={
                "run": cfg.run.model_copy(update={"seed": seed}),
                "sim": cfg.sim.model_copy(update={"world": world_p}),
            }
        )
        world = build_world(cfg)
        lockstep = build_lockstep(cfg, world, build_cycle(cfg, lec=lec))
        result = lockstep.run(None, 8.0 if quick else 30.0)
        name = f"run/{strategy}/{speed}/{track}/{model}/{seed}"
        arrays[name] = np.array([_record_row(r) for r in result.records], np.float64)
        arrays[name + "/oot_segments"] = np.array(result.out_of_track_segments, dtype="U16")
        arrays[name + "/sources"] = np.array([r.command.source for r in result.records], dtype="U16")
        summaries[name] = metrics(cfg, RunSpec(strategy, speed, track, 1), result)
    return arrays, summaries


def dump(out: Path, quick: bool) -> None:
    frames, _ = dump_frames(quick)
    runs, summaries = dump_runs(quick)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("wb") as f:
        np.savez_compressed(f, summaries=np.array(json.dumps(summaries, sort_keys=True)), **frames, **runs)
    print(f"{len(frames)} frames, {len(runs) // 3} runs -> {out}")


def _compare_frames(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    if a.shape != b.shape:
        return {"identical": False, "shape": [list(a.shape), list(b.shape)]}
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
    return {
        "identical": bool(np.array_equal(a, b)),
        "max_abs_diff": int(diff.max()),
        "pixels_differing": int(np.count_nonzero(diff)),
    }


def compare(old_path: Path, new_path: Path, json_out: Path | None) -> int:
    with np.load(old_path, allow_pickle=False) as old, np.load(new_path, allow_pickle=False) as new:
        keys_old, keys_new = set(old.files), set(new.files)
        report: dict[str, Any] = {
            "only_in_old": sorted(keys_old - keys_new),
            "only_in_new": sorted(keys_new - keys_old),
        }
        frames = sorted(k for k in keys_old & keys_new if k.startswith("frame/"))
        by_case: dict[str, dict[str, Any]] = {}
        for k in frames:
            case = "/".join(k.split("/")[1:3])
            entry = by_case.setdefault(case, {"frames": 0, "identical": 0, "max_abs_diff": 0})
            cmp = _compare_frames(old[k], new[k])
            entry["frames"] += 1
            entry["identical"] += int(cmp["identical"])
            entry["max_abs_diff"] = max(entry["max_abs_diff"], cmp.get("max_abs_diff", 255))
        digest = hashlib.sha256()
        for k in frames:
            digest.update(new[k].tobytes())
        runs: dict[str, Any] = {}
        for k in sorted(k for k in keys_old & keys_new if k.startswith("run/") and k.count("/") == 5):
            a, b = old[k], new[k]
            same = a.shape == b.shape and bool(np.array_equal(a, b))
            same &= all(np.array_equal(old[k + sfx], new[k + sfx]) for sfx in ("/oot_segments", "/sources"))
            runs[k] = {"cycles": [len(a), len(b)], "identical": same, "out_of_track": [int(a[-1, 11]), int(b[-1, 11])]}
        summaries_same = str(old["summaries"]) == str(new["summaries"])
    report.update(
        {
            "frames": len(frames),
            "frames_identical": sum(e["identical"] for e in by_case.values()),
            "frames_sha256": digest.hexdigest(),
            "by_case": by_case,
            "runs": runs,
            "run_metrics_identical": summaries_same,
        }
    )
    ok = (
        not report["only_in_old"]
        and not report["only_in_new"]
        and report["frames_identical"] == len(frames)
        and all(r["identical"] for r in runs.values())
        and summaries_same
    )
    report["all_identical"] = ok
    text = json.dumps(report, indent=2, sort_keys=True)
    if json_out is not None:
        json_out.write_text(text + "\n", encoding="utf-8")
    print(
        f"frames identical: {report['frames_identical']}/{len(frames)}; runs identical: "
        f"{sum(r['identical'] for r in runs.values())}/{len(runs)}; metrics identical: {summaries_same}"
    )
    return 0 if ok else 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump", help="render the frames and run the lockstep runs of this source tree")
    d.add_argument("--out", type=Path, required=True)
    d.add_argument("--quick", action="store_true", help="fewer tracks, poses and runs")
    c = sub.add_parser("compare", help="compare two dumps")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    c.add_argument("--json", type=Path, default=None, help="write the report here")
    args = ap.parse_args()
    if args.cmd == "dump":
        dump(args.out, args.quick)
        return
    for path in (args.old, args.new):
        if not path.is_file():
            print(f"{path}: no such dump", file=sys.stderr)
            sys.exit(2)
    sys.exit(compare(args.old, args.new, args.json))


if __name__ == "__main__":
    main()
