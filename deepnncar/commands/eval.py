"""`deepnncar eval`: lockstep runs of strategies x speeds x tracks, with a progress bar; results.json + a table."""

from __future__ import annotations

import argparse
from pathlib import Path

from deepnncar.commands.common import (
    add_config_options,
    config_from_args,
    float_list,
    name_list,
    positive_int,
    strategy_choices,
    write_json_atomic,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("eval", help="evaluate strategies in the lockstep simulator")
    p.add_argument("--strategy", type=name_list(strategy_choices()), default=["cv"], help="e.g. cv,lec,dw")
    p.add_argument("--speed", type=float_list, default=[0.25], help="set speeds in m/s, e.g. 0.25,0.35")
    p.add_argument("--track", type=name_list(), default=["track1"], help="track names or paths, comma-separated")
    p.add_argument("--laps", type=positive_int, default=10)
    p.add_argument("--out", type=Path, required=True, help="output folder for results.json")
    add_config_options(p)
    p.set_defaults(func=run)


def format_table(rows: list[dict]) -> str:
    head = (
        f"{'strategy':8} {'track':8} {'speed':>5} {'laps':>4} {'out':>4} {'interv':>6} {'v_mean':>6} {'steer_rms':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['strategy']:8} {r['track']:8} {r['speed']:5.2f} {r['laps']:4d} {r['out_of_track']:4d} "
            f"{r['interventions']:6d} {r['mean_speed_mps']:6.3f} {r['steering_rate_rms']:9.1f}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.runtime.build import load_agent, load_lec
    from deepnncar.runtime.evaluation import RunSpec, evaluate, run_config
    from deepnncar.sim.track import load_track

    cfg = config_from_args(args, {})
    for speed in args.speed:
        if not 0 < speed <= 1.0:
            raise UserError("--speed", f"{speed} m/s is outside (0, 1]")
    for track in args.track:
        load_track(resolve_track(track))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(str(args.out), f"cannot create: {exc.strerror}") from None
    specs = [RunSpec(s, v, t, args.laps) for t in args.track for s in args.strategy for v in args.speed]
    lec = load_lec(cfg) if any(s in ("lec", "simplex", "fw", "dw") for s in args.strategy) else None
    agent_cfg = run_config(cfg, RunSpec("dw", 0.25, args.track[0], 1))
    if "dw" in args.strategy:
        load_agent(agent_cfg)  # a bad Q-table fails here, in one line, before the progress bar starts
    rows = []
    with tqdm(total=len(specs) * args.laps, unit="lap", desc="eval") as bar:
        for spec in specs:
            bar.set_postfix_str(f"{spec.strategy} {spec.speed_mps:.2f} m/s {spec.track}")
            agent = load_agent(agent_cfg) if spec.strategy == "dw" else None
            laps_done = [0]

            def on_cycle(record, _done=laps_done, _bar=bar) -> None:
                laps = record.truth.laps
                if laps > _done[0]:
                    _bar.update(laps - _done[0])
                    _done[0] = laps

            row, _ = evaluate(cfg, spec, lec=lec, agent=agent, on_cycle=on_cycle)
            bar.update(max(0, spec.laps - laps_done[0]))
            rows.append(row)
    write_json_atomic(args.out / "results.json", rows)
    print(format_table(rows))
    print(f"wrote {args.out / 'results.json'}")
    return 0
