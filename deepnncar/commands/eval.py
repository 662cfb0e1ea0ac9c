"""`deepnncar eval`: lockstep runs of strategies x speeds x tracks x seeds, with a progress bar.

Writes results.json (one row per run) and summary.json (the command, and per strategy x speed x track the mean and
min-max over seeds), and prints both tables.
For dw the set speed is the agent's ceiling ν_MAX, not the speed it drives, so every out-of-track figure is printed
with the strategy's mean speed beside it (as the paper's speed box plot sits beside its out-of-track bars).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from deepnncar.commands.common import (
    add_config_options,
    config_from_args,
    float_list,
    int_list,
    name_list,
    positive_int,
    strategy_choices,
    write_json_atomic,
)

if TYPE_CHECKING:
    from tqdm import tqdm

    from deepnncar.lab.lockstep import CycleRecord


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("eval", help="evaluate strategies in the lockstep simulator")
    p.add_argument("--strategy", type=name_list(strategy_choices()), default=["cv"], help="e.g. cv,lec,dw")
    p.add_argument("--speed", type=float_list, default=[0.25], help="set speeds in m/s, e.g. 0.25,0.35")
    p.add_argument("--track", type=name_list(), default=["track1"], help="track names or paths, comma-separated")
    p.add_argument("--laps", type=positive_int, default=10)
    p.add_argument("--seeds", type=int_list, help="world seeds, e.g. 0,1,2,3,4 (default: run.seed); one run each")
    p.add_argument("--out", type=Path, required=True, help="output folder for results.json")
    add_config_options(p)
    p.set_defaults(func=run)


def format_table(rows: list[dict]) -> str:
    head = (
        f"{'strategy':8} {'track':8} {'speed':>5} {'seed':>4} {'laps':>4} {'out':>4} {'v_mean':>6} {'interv':>6} "
        f"{'curve':>5} {'steer_rms':>9} {'unvisited':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        share = r.get("unvisited_share")
        lines.append(
            f"{r['strategy']:8} {r['track']:8} {r['speed']:5.2f} {r.get('seed', 0):4d} {r['laps']:4d} "
            f"{r['out_of_track']:4d} {r['mean_speed_mps']:6.3f} {r['interventions']:6d} "
            f"{r['out_of_track_by_segment'].get('in_curve', 0):5d} {r['steering_rate_rms']:9.1f} "
            f"{'-' if share is None else f'{share:.1%}':>9}"
        )
    return "\n".join(lines)


def format_summary(summary: list[dict]) -> str:
    """Per track: out-of-track mean [min-max] over seeds @ mean speed, strategies x set speeds."""
    lines = []
    for track in dict.fromkeys(e["track"] for e in summary):
        entries = [e for e in summary if e["track"] == track]
        speeds = sorted({e["speed"] for e in entries})
        seeds = max(len(e["seeds"]) for e in entries)
        lines.append(
            f"{track}: out-of-track mean [min-max] over {seeds} seed(s) @ mean speed m/s; set speed (DW: "
            "ceiling) in the header"
        )
        lines.append(f"{'strategy':8} " + " ".join(f"{v:>19.2f}" for v in speeds))
        for strategy in dict.fromkeys(e["strategy"] for e in entries):
            cells = []
            for v in speeds:
                e = next((x for x in entries if x["strategy"] == strategy and x["speed"] == v), None)
                cells.append(f"{'-':>19}" if e is None else f"{oot_cell(e):>19}")
            lines.append(f"{strategy:8} " + " ".join(cells))
    return "\n".join(lines)


def oot_cell(e: dict) -> str:
    o = e["out_of_track"]
    return f"{o['mean']:.1f} [{o['min']:g}-{o['max']:g}] @{e['mean_speed_mps']['mean']:.2f}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from deepnncar.build import load_agent, load_lec
    from deepnncar.config import resolve_track
    from deepnncar.errors import UserError
    from deepnncar.lab.evaluation import RunSpec, evaluate, run_config
    from deepnncar.report.runs import dw_extras, summarise_seeds, with_seed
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
    seeds = args.seeds or [cfg.run.seed]
    specs = [RunSpec(s, v, t, args.laps) for t in args.track for s in args.strategy for v in args.speed]
    tasks = [(spec, seed) for spec in specs for seed in seeds]
    lec = load_lec(cfg) if any(s in ("lec", "simplex", "fw", "dw") for s in args.strategy) else None
    if "dw" in args.strategy:
        load_agent(cfg)  # a bad Q-table fails here, in one line, before the progress bar starts
    rows = []
    with tqdm(total=len(tasks) * args.laps, unit="lap", desc="eval") as bar:
        for spec, seed in tasks:
            bar.set_postfix_str(f"{spec.strategy} {spec.speed_mps:.2f} m/s {spec.track} seed {seed}")
            run_cfg = with_seed(cfg, seed)
            # dw: the set speed of this run is the agent's ceiling nu_MAX (load_agent)
            agent = load_agent(run_config(run_cfg, spec)) if spec.strategy == "dw" else None
            laps_done = [0]

            def on_cycle(record: CycleRecord, _done: list[int] = laps_done, _bar: tqdm = bar) -> None:
                laps = record.truth.laps
                if laps > _done[0]:
                    _bar.update(laps - _done[0])
                    _done[0] = laps

            row, _ = evaluate(run_cfg, spec, lec=lec, agent=agent, on_cycle=on_cycle)
            bar.update(max(0, spec.laps - laps_done[0]))
            row["seed"] = seed
            if agent is not None:
                row.update(dw_extras(agent))
            rows.append(row)
    summary = summarise_seeds(rows)
    write_json_atomic(args.out / "results.json", rows)
    write_json_atomic(args.out / "summary.json", {"command": command_line(), "summary": summary})
    print(format_table(rows))
    print(format_summary(summary))
    print(f"wrote {args.out / 'results.json'} and {args.out / 'summary.json'}")
    return 0


def command_line() -> str:
    import shlex
    import sys

    return "deepnncar " + " ".join(shlex.quote(a) for a in sys.argv[1:])
