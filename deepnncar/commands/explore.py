"""`deepnncar explore`: Q-learning exploration of the dynamic-weighted strategy in the lockstep simulator.

Writes the Q-table (NAME.npz, atomically), its learning curve (NAME.png) and its provenance (NAME.json: the command,
seed, budget, wall time, the LEC's and the world config's sha256, coverage and the per-run figures behind the curve),
then prints the coverage of the state-action space and the weights the learned table settles at over θ_L × θ_C
(the paper's weight table).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from deepnncar.commands.common import (
    add_config_options,
    check_writable_file,
    config_from_args,
    positive_int,
    write_json_atomic,
)

if TYPE_CHECKING:
    from deepnncar.config import Config
    from deepnncar.lab.explore import ExploreResult

LEGEND_RUNS = 8  # more runs than this are drawn faint, with the first and last fifth averaged
MOVING_WINDOW = 50  # decisions averaged in the learning curve (~6.5 s of driving at 130 ms per cycle)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "explore",
        help="learn the dynamic-weighted strategy's Q-table in the lockstep simulator",
        description="epsilon-greedy Q-learning runs, each from W_L = 0.5 at a seeded random track position "
        "(paper section 'Exploration'); --seed seeds the start positions, the exploration and the worlds.",
    )
    p.add_argument("--track", default="track1", help="track name in configs/tracks/ or a path")
    p.add_argument("--runs", type=positive_int, default=5, help="exploration runs (paper: 5)")
    p.add_argument("--steps", type=positive_int, default=1000, help="decisions per run (paper: 1000)")
    p.add_argument("--out", type=Path, required=True, help="Q-table to write, e.g. qtables/dw-track1.npz")
    p.add_argument("--resume", type=Path, help="continue learning from this Q-table")
    p.add_argument("--force", action="store_true", help="overwrite --out (and its .png) if they exist")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_options(p)
    p.set_defaults(func=run)


def check_outputs(out: Path, force: bool) -> Path:
    """Refuse a bad --out before any work is done; returns the learning-curve path beside it."""
    from deepnncar.errors import UserError

    if out.suffix != ".npz":
        raise UserError(str(out), "the Q-table must be an .npz file")
    png = out.with_suffix(".png")
    check_writable_file(out)
    if not force:
        for path in (out, png, out.with_suffix(".json")):
            if path.exists():
                raise UserError(str(path), "exists (use --force to overwrite)")
    return png


def run(args: argparse.Namespace) -> int:
    from deepnncar.build import load_lec
    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.lab.explore import exploration_params, explore
    from deepnncar.rl.qtable import load_qtable, save_qtable
    from deepnncar.rl.report import coverage, format_steering_table, weights_from_table
    from deepnncar.sim.track import load_track

    cfg = config_from_args(args, {"track": "run.track"})
    if cfg.hal != "sim":
        raise UserError("--hal", "explore runs in the lockstep simulator only (hal: sim)")
    png = check_outputs(args.out, args.force)
    load_track(resolve_track(args.track))
    table = load_qtable(args.resume) if args.resume is not None else None
    lec = load_lec(cfg)

    t0 = time.perf_counter()
    result = explore(
        cfg, args.track, args.runs, args.steps, cfg.run.seed, lec, table=table, progress=not args.no_progress
    )
    wall_s = time.perf_counter() - t0
    save_qtable(args.out, result.table)
    write_learning_curve(result, png, title=f"{args.track}: {args.runs} runs x {args.steps} steps, seed {cfg.run.seed}")
    write_json_atomic(args.out.with_suffix(".json"), provenance(cfg, args, result, wall_s))

    print(format_runs(result))
    cov = coverage(result.table)
    print(
        f"coverage: {cov.visited_pairs}/{cov.total_pairs} state-action pairs ({cov.fraction:.2%}), "
        f"{cov.visited_states}/{cov.total_states} states ({cov.state_fraction:.2%})"
    )
    print(f"wall time {wall_s:.0f} s, {result.updates} updates")
    print("weights the greedy policy settles at (W_L/W_C) from W_L = 0.5, by θ_C (rows) and θ_L (columns):")
    print(format_steering_table(weights_from_table(result.table, exploration_params(cfg))))
    print(f"wrote {args.out}, {png} and {args.out.with_suffix('.json')}")
    return 0


def world_hash(cfg: Config, track: str) -> str:
    """sha256 over what the learned pair depends on besides the LEC: the simulator's and the lockstep's config, the
    actuation (throttle curve), the lane detector's config and the track file."""
    import hashlib
    import json

    from deepnncar.config import resolve_track
    from deepnncar.report.runs import sha256_file

    parts = {k: getattr(cfg, k).model_dump(mode="json") for k in ("sim", "lockstep", "actuation", "lane_detection")}
    parts["track_sha256"] = sha256_file(resolve_track(track))
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def provenance(cfg: Config, args: argparse.Namespace, result: ExploreResult, wall_s: float) -> dict[str, Any]:
    import shlex
    import subprocess
    import sys

    from deepnncar.report.runs import sha256_file
    from deepnncar.rl.report import coverage

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    cov = coverage(result.table)
    return {
        "command": "deepnncar " + shlex.join(sys.argv[1:]),
        "git_commit": commit or None,
        "track": args.track,
        "seed": cfg.run.seed,
        "runs": args.runs,
        "steps": args.steps,
        "resumed_from": None if args.resume is None else str(args.resume),
        "wall_s": round(wall_s, 1),
        "updates": result.updates,
        "lec_model": os.path.relpath(cfg.lec.model),
        "lec_sha256": sha256_file(Path(cfg.lec.model)),
        "world_config_sha256": world_hash(cfg, args.track),
        "agent_params": cfg.rl.agent.model_dump(mode="json"),
        "coverage": {
            "visited_pairs": cov.visited_pairs,
            "total_pairs": cov.total_pairs,
            "visited_states": cov.visited_states,
            "total_states": cov.total_states,
        },
        "per_run": [
            {
                "start_m": round(r.start_s, 3),
                "world_seed": r.world_seed,
                "decisions": r.decisions,
                "return": round(r.total_reward, 4),
                "mean_reward": round(float(r.rewards.mean()), 5) if r.rewards.size else None,
                "episodes_ended": r.episodes_ended,
                "interventions": r.interventions,
                "sim_time_s": round(r.sim_time_s, 2),
                "pairs_after": r.coverage.visited_pairs,
                "states_after": r.coverage.visited_states,
                "max_nu_driven_pwm": float(r.applied_throttle_pwm.max()) if r.applied_throttle_pwm.size else None,
            }
            for r in result.runs
        ],
    }


def format_runs(result: ExploreResult) -> str:
    head = f"{'run':>3} {'start_m':>7} {'steps':>5} {'reward':>7} {'out':>4} {'interv':>6} {'sim_s':>6} {'coverage':>8}"
    lines = [head, "-" * len(head)]
    for i, r in enumerate(result.runs, 1):
        lines.append(
            f"{i:3d} {r.start_s:7.2f} {r.decisions:5d} {r.total_reward:7.1f} {r.episodes_ended:4d} "
            f"{r.interventions:6d} {r.sim_time_s:6.0f} {r.coverage.fraction:8.2%}"
        )
    return "\n".join(lines)


def write_learning_curve(result: ExploreResult, path: Path, title: str) -> None:
    """Two panels: moving-average reward per decision (one line per run); return and coverage after each run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), constrained_layout=True)
    curves = result.moving_reward(MOVING_WINDOW)
    if len(curves) <= LEGEND_RUNS:
        for i, curve in enumerate(curves, 1):
            ax1.plot(range(1, len(curve) + 1), curve, label=f"run {i}", linewidth=1)
    else:  # too many to tell apart: each run faint, first and last fifth of the runs averaged
        for curve in curves:
            ax1.plot(range(1, len(curve) + 1), curve, color="0.8", linewidth=0.5)
        fifth = max(1, len(curves) // 5)
        for part, label, color in ((curves[:fifth], "first", "tab:blue"), (curves[-fifth:], "last", "tab:red")):
            n = min(len(c) for c in part)
            mean = np.mean([c[:n] for c in part], axis=0)
            ax1.plot(range(1, n + 1), mean, color=color, linewidth=1.5, label=f"mean of the {label} {fifth} runs")
    ax1.set_xlabel("decision step in the run (1 step = 1 cycle, ~0.13 s)")
    ax1.set_ylabel(f"reward ν·(1 − t̂), m/s (mean of last {MOVING_WINDOW})")
    ax1.set_title(title)
    ax1.grid(True, alpha=0.3)
    ax1.legend(fontsize="small", ncol=min(5, max(1, len(result.runs))))
    runs = list(range(1, len(result.runs) + 1))
    ax2.bar(runs, result.returns(), color="tab:blue", alpha=0.6)
    ax2.set_xlabel("exploration run")
    ax2.set_ylabel("return per run (sum of rewards, m/s)", color="tab:blue")
    if len(runs) <= LEGEND_RUNS:
        ax2.set_xticks(runs)
    ax3 = ax2.twinx()
    ax3.plot(runs, [100.0 * r.coverage.fraction for r in result.runs], "o-", color="tab:red")
    ax3.set_ylabel("state-action pairs visited, % (after the run)", color="tab:red")
    ax3.set_ylim(bottom=0)
    _save_atomic(fig, path)
    plt.close(fig)


def _save_atomic(fig: object, path: Path) -> None:
    from deepnncar.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)  # type: ignore[attr-defined]
