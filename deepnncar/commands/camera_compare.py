"""`deepnncar camera-compare`: the simulated webcam's frame beside the real car's, with the same statistics of both."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from deepnncar.commands.common import add_config_options, config_from_args, positive_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from deepnncar.paths import project_root

    p = subparsers.add_parser(
        "camera-compare",
        help="render the simulated frame at a pose like the real frame's and print both frames' statistics",
        description="Statistics of the real webcam frame (data/real-car/frame0.png) and of the simulated one at a "
        "pose like it, computed the same way below the overlay rows (docs/simulator.md, 'The camera').",
    )
    p.add_argument(
        "--reference",
        type=Path,
        default=project_root() / "data" / "real-car",
        help="folder with frame0.png (and frame1.png, frame2.png)",
    )
    p.add_argument("--track", default="track1-kidney", help="track name or path (default: the camera's fit pose's)")
    p.add_argument("--s", type=float, default=None, help="arc length of the car's centre (m); default: mid-turn")
    p.add_argument("--offset", type=float, default=None, help="lateral offset, + = left (m); default -0.06")
    p.add_argument("--speed", type=positive_float, default=0.65, help="speed of the moving frame (m/s)")
    p.add_argument("--out", type=Path, help="write the figures as JSON here")
    p.add_argument("--picture", type=Path, help="write the side-by-side picture (PNG) here")
    add_config_options(p)
    p.set_defaults(func=run)


def _row(name: str, real: float | None, sim: float, fmt: str, goal: dict | None = None) -> str:
    real_s = "-" if real is None else format(real, fmt)
    ratio = "" if real in (None, 0) else f"x{sim / real:.2f}"
    verdict = "" if goal is None else f"{goal['goal']}: {'met' if goal['met'] else 'MISSED'}"
    return f"{name:34s} {real_s:>9s} {format(sim, fmt):>9s} {ratio:>7s}  {verdict}"


def run(args: argparse.Namespace) -> int:
    import cv2

    from deepnncar.commands.common import check_writable_file, write_json_atomic
    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.lab import camera_compare as cc
    from deepnncar.sim.render import Renderer
    from deepnncar.sim.track import load_track

    cfg = config_from_args(args, {})
    for path in (args.out, args.picture):
        if path is not None:
            check_writable_file(path)
    frames = cc.load_real_frames(args.reference)
    if "frame0" not in frames:
        raise UserError(str(args.reference / "frame0.png"), "missing or not an image")
    track = load_track(resolve_track(args.track))
    d = cc.DEFAULT_POSE
    pose = cc.Pose(
        track.name,
        d.s if args.s is None else args.s,
        d.lateral_offset_m if args.offset is None else args.offset,
        args.speed,
    )
    if not 0.0 <= pose.s < track.length_m:
        raise UserError("--s", f"must be in [0, {track.length_m:.2f}) m on {track.name}, got {pose.s}")
    ld = cfg.lane_detection
    rp = cfg.sim.render
    lit, bare = Renderer(track, rp), Renderer(track, rp.model_copy(update={"glare_gain": 0.0}))
    render = cc.pose_renderer(track, pose, lit, bare, cfg.sim.vehicle.wheelbase_m)
    real = cc.real_stats(frames, ld)
    sim, sim_frames = cc.sim_stats(render, ld, pose.speed_mps, seed=cfg.run.seed)
    goals = cc.goals(real, sim)
    real_profile = cc.radial_profile(frames["frame0"])
    result: dict[str, Any] = {
        "pose": vars(pose),
        "overlay_rows": cc.OVERLAY_ROWS,
        "real": real,
        "sim": sim,
        "goals": goals,
        "vignetting": {
            "real_profile": real_profile,
            "sim_profile": cc.radial_profile(sim_frames["rest"]),
            "fit_to_real": dict(zip(("radius_px", "sharpness"), cc.fit_vignetting(real_profile), strict=True)),
            "used": {"radius_px": rp.vignette_radius_px, "sharpness": rp.vignette_sharpness},
        },
        "tarp_median_bgr": {"real": cc.tarp_median(frames["frame0"]), "sim": cc.tarp_median(sim_frames["bare"])},
    }
    print(
        f"pose: {track.name} s={pose.s:.2f} m, offset {pose.lateral_offset_m:+.2f} m; below row "
        f"{cc.OVERLAY_ROWS} of 240"
    )
    print(f"{'':34s} {'real':>9s} {'sim':>9s} {'ratio':>7s}")
    print(_row("HSV value mean", real["v_mean"], sim["v_mean"], ".1f", goals["v_mean"]))
    print(_row("HSV value std", real["v_std"], sim["v_std"], ".1f"))
    print(_row("HSV saturation mean", real["s_mean"], sim["s_mean"], ".1f", goals["s_mean"]))
    print(_row("HSV saturation std", real["s_std"], sim["s_std"], ".1f"))
    print(_row("bright (>=215) in ROI rows 30-60", real["bright_roi"], sim["bright_roi"], ".4f", goals["bright_roi"]))
    print(_row("  of which tape", None, sim["bright_roi_tape"], ".4f"))
    print(_row("  of which glare", None, sim["bright_roi_glare"], ".4f"))
    print(
        _row("Laplacian variance at rest", real["laplacian_var"], sim["laplacian_var"], ".0f", goals["laplacian_var"])
    )
    print(_row(f"Laplacian variance at {pose.speed_mps:.2f} m/s", None, sim["laplacian_var_moving"], ".0f"))
    others = ", ".join(f"{k} {v:.0f}" for k, v in real["laplacian_var_others"].items())
    print(f"  (real frame0 was taken while driving; the more blurred real frames: {others})")
    for name, tapes in (("real", real["tapes"]), ("sim", sim["tapes"])):
        rows = (
            "; ".join(
                f"rows {t['row_first']}-{t['row_last']}, cols {t['col_first']}-{t['col_last']} ({t['area']} px)"
                for t in tapes
            )
            or "none"
        )
        print(f"tapes in the 200x66 frame, {name}: {rows}")
    fit = result["vignetting"]["fit_to_real"]
    print(
        f"vignetting fitted to frame0: half at {fit['radius_px']:.0f} px, sharpness {fit['sharpness']:.0f} "
        f"(in use: {rp.vignette_radius_px:.0f}, {rp.vignette_sharpness:.0f})"
    )
    print(f"tarp median BGR: real {result['tarp_median_bgr']['real']}, sim {result['tarp_median_bgr']['sim']}")
    if args.out is not None:
        write_json_atomic(args.out, result)
        print(f"wrote {args.out}")
    if args.picture is not None:
        picture = cc.side_by_side(
            frames["frame0"], {"at rest": sim_frames["rest"], f"{pose.speed_mps:.2f} m/s": sim_frames["moving"]}, ld
        )
        if not cv2.imwrite(str(args.picture), picture):
            raise UserError(str(args.picture), "could not write the picture")
        print(f"wrote {args.picture}")
    return 0
