"""Fit the simulated world's free parameters against the paper's two single-controller baselines, and nothing else.

Targets (paper 'Experiments on Weighted Simplex Performance', figure 'carsimples', and 'Performance of the
Controllers', figure 'lecperformance'): out-of-track in 10 laps of track 1 for CV and LEC at 0.25-0.65 m/s, overall
and in the curved segments. The fixed-weighted, dynamic-weighted and simplex figures never enter the fit: they are
what the fitted world is for testing. docs/simulator.md "Calibration" gives the parameters, the result and the gap.

Search: coordinate descent over each parameter's coarse grid (one seed, --coarse-laps laps per run), then the
final value at --seeds seeds of --laps laps. Every evaluation is appended to OUT/progress.jsonl as it finishes,
and every run to OUT/runs.jsonl, so the fit can be watched and an interrupted fit keeps what it learned.
Objective: the sum of |ours - paper| over the ten overall cells plus --curved-weight times the same over the ten
curved cells (in_curve events).

Usage: python scripts/fit_world.py --out docs/fit [--jobs 2] [--laps 10] [--seeds 0,1,2] [--coarse-laps 5]
       [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deepnncar.commands.common import parse_set
from deepnncar.errors import EXIT_USER_ERROR, UserError
from deepnncar.report.paper import PAPER_CURVED_OOT, PAPER_SPEEDS_MPS, PAPER_TRACK1_OOT

STRATEGIES = ("cv", "lec")  # the paper's two baselines; nothing blended ever enters the fit
TRACK = "track1"


@dataclass(frozen=True)
class FreeParameter:
    key: str  # dotted config key
    name: str
    unit: str
    bounds: tuple[Any, ...]  # number/integer: the physically plausible (low, high); choice: every value allowed
    coarse: tuple[Any, ...]  # the coarse grid; its first value is the search's starting point
    kind: str = "number"  # "number", "integer" or "choice"

    def admits(self, value: Any) -> bool:
        if self.kind == "choice":
            return value in self.bounds
        return bool(self.bounds[0] <= value <= self.bounds[1])

    def parse(self, text: str) -> Any:
        """A --grid value as the config takes it (one-line exit on bad input)."""
        if self.kind == "choice":
            return text
        try:
            return int(text) if self.kind == "integer" else float(text)
        except ValueError:
            kind = "an integer" if self.kind == "integer" else "a number"
            raise UserError(f"--grid {self.key}", f"{text!r} is not {kind}") from None


# At most three, each a physical quantity that the reference data cannot pin down (docs/simulator.md). The glare's
# strength was one on the first camera; the camera matched to the real frame fixes it from that frame, so it is no
# longer free (docs/simulator.md "Calibration"). The frame age was one until the fourth pass; the world now charges
# each cycle the frame the authors' camera path gives it (sim.world.frame_age_model: capture_queue). Since the fifth
# pass two facts about that path are free, because neither the paper nor the reference data says which held on the
# car that made the CV and LEC figures (docs/simulator.md "Fifth pass"): whether a camera thread, a one-slot queue and
# the buffer actor stood between the driver and the pipeline (the authors' Autonomous.py) or the pipeline's loop
# read the camera itself (their single-process driving server); and how many driver buffers refill while the reader
# works, 4 with OpenCV's default and a reader that holds its last buffer, 5 with OpenCV 3's copy-and-requeue.
FREE_PARAMETERS: tuple[FreeParameter, ...] = (
    FreeParameter("sim.world.capture_path", "camera path", "", ("direct", "actors"), ("direct", "actors"), "choice"),
    FreeParameter("sim.world.capture_buffers", "driver buffers refilling", "", (4, 5), (4, 5), "integer"),
)
# Free only when named with --grid (e.g. with --set sim.world.frame_age_model=constant, the third pass's world).
OPTIONAL_PARAMETERS: tuple[FreeParameter, ...] = (
    FreeParameter("sim.world.frame_age_s", "camera frame age", "s", (0.03, 0.40), (0.2, 0.3, 0.4)),
)

_LEC: Any = None


def _repo_relative(path: Path, root: Path) -> str:
    """The path as written in a committed file: relative to the repo when inside it, so any checkout compares equal."""
    return (
        path.resolve().relative_to(root.resolve()).as_posix()
        if path.resolve().is_relative_to(root.resolve())
        else str(path)
    )


def _init_worker(overrides: dict[str, Any] | None = None) -> None:
    """Load the LEC once per worker, from the config the runs use: `--set lec.model=...` reaches it."""
    global _LEC
    from deepnncar.build import load_lec
    from deepnncar.config import load_config

    _LEC = load_lec(load_config(overrides=overrides or {}))


def _lec_sha256() -> str:
    """The sha256 of the ONNX file this worker's LEC was loaded from, recorded with each LEC run."""
    import hashlib

    return hashlib.sha256(Path(_LEC.path).read_bytes()).hexdigest()


def run_cell(overrides: dict[str, Any], strategy: str, speed: float, seed: int, laps: int) -> dict[str, Any]:
    """One lockstep run; its overall and curved out-of-track count."""
    from deepnncar.config import load_config
    from deepnncar.lab.evaluation import RunSpec, evaluate

    cfg = load_config(overrides={**overrides, "run.seed": seed})
    row, _ = evaluate(cfg, RunSpec(strategy, speed, TRACK, laps), lec=_LEC if strategy == "lec" else None)
    model = {"lec_onnx_sha256": _lec_sha256()} if strategy == "lec" else {}
    return {
        "strategy": strategy,
        "speed": speed,
        "seed": seed,
        "laps": row["laps"],
        "out_of_track": row["out_of_track"],
        "curved": row["out_of_track_by_segment"].get("in_curve", 0),
        "mean_speed_mps": row["mean_speed_mps"],
        "interventions": row["interventions"],
        **model,
    }


def cell_table(rows: list[dict[str, Any]], laps: int) -> dict[str, Any]:
    """Mean over seeds per (strategy, speed), scaled to 10 laps; min and max over seeds; residuals to the paper."""
    table: dict[str, Any] = {}
    scale = 10.0 / laps
    for strategy in STRATEGIES:
        cells = []
        for i, speed in enumerate(PAPER_SPEEDS_MPS):
            mine = [r for r in rows if r["strategy"] == strategy and r["speed"] == speed]
            overall = [r["out_of_track"] * scale for r in mine]
            curved = [r["curved"] * scale for r in mine]
            mean = sum(overall) / len(overall)
            cmean = sum(curved) / len(curved)
            cells.append(
                {
                    "speed": speed,
                    "overall": mean,
                    "overall_min": min(overall),
                    "overall_max": max(overall),
                    "paper": PAPER_TRACK1_OOT[strategy][i],
                    "residual": mean - PAPER_TRACK1_OOT[strategy][i],
                    "curved": cmean,
                    "curved_paper": PAPER_CURVED_OOT[strategy][i],
                    "curved_residual": cmean - PAPER_CURVED_OOT[strategy][i],
                    "mean_speed_mps": sum(r["mean_speed_mps"] for r in mine) / len(mine),
                    "seeds": sorted(r["seed"] for r in mine),
                }
            )
        table[strategy] = cells
    return table


def goal(table: dict[str, Any]) -> dict[str, Any]:
    """The issue's goal on the ten overall cells."""
    res = [c["residual"] for s in STRATEGIES for c in table[s]]
    rising = {s: table[s][-1]["overall"] - table[s][0]["overall"] for s in STRATEGIES}
    return {
        "max_abs_residual": max(abs(r) for r in res),
        "sum_abs_residual": sum(abs(r) for r in res),
        "rise_0.65_minus_0.25": rising,
        "met": all(abs(r) <= 4 for r in res) and sum(abs(r) for r in res) <= 15 and min(rising.values()) >= 6,
    }


def world_record(overrides: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of the simulated world the final evaluation ran on (the config's `sim` section with the
    fitted values), and the LEC it drove: what configs/default.yaml freezes (tests/test_fit_world.py)."""
    import hashlib

    from deepnncar.config import load_config, resolve_track
    from deepnncar.paths import project_root

    cfg = load_config(overrides=overrides)
    lec = project_root() / cfg.lec.model
    track = Path(resolve_track(TRACK))
    return {
        "sim": json.loads(cfg.sim.model_dump_json()),
        "lec_model": _repo_relative(Path(cfg.lec.model), project_root()),  # not the worktree's absolute path
        "lec_onnx_sha256": hashlib.sha256(lec.read_bytes()).hexdigest() if lec.exists() else None,
        "track": _repo_relative(track, project_root()),  # the fit's track 1: its shape is part of the world
        "track_sha256": hashlib.sha256(track.read_bytes()).hexdigest(),
    }


def objective(table: dict[str, Any], curved_weight: float) -> float:
    return sum(abs(c["residual"]) + curved_weight * abs(c["curved_residual"]) for s in STRATEGIES for c in table[s])


class Fit:
    def __init__(
        self, args: argparse.Namespace, pool: ProcessPoolExecutor, params: tuple[FreeParameter, ...] = FREE_PARAMETERS
    ) -> None:
        self.args = args
        self.pool = pool
        self.params = params
        self.base = parse_set(args.set or [])
        self.progress = args.out / "progress.jsonl"
        self.evaluations: list[dict[str, Any]] = []
        self.reuse: list[dict[str, Any]] = []
        if args.reuse is not None:  # runs of an unchanged part of the world (e.g. CV when only the LEC changed)
            self.reuse = [json.loads(line) for line in args.reuse.read_text().splitlines() if line.strip()]
        self.t0 = time.perf_counter()

    def evaluate(self, values: tuple[Any, ...], seeds: list[int], laps: int, stage: str) -> dict[str, Any]:
        overrides = {**self.base, **{p.key: v for p, v in zip(self.params, values, strict=True)}}
        named = dict(zip([p.key for p in self.params], values, strict=True))
        reused: list[dict[str, Any]] = []
        done: set[tuple[str, float, int]] = set()
        for r in self.reusable():
            key = (r["strategy"], r["speed"], r["seed"])
            if r["values"] == named and r["laps"] == laps and r["seed"] in seeds and key not in done:
                reused.append(r)
                done.add(key)
        jobs = [
            self.pool.submit(run_cell, overrides, s, v, seed, laps)
            for seed in seeds
            for s in STRATEGIES
            for v in PAPER_SPEEDS_MPS
            if (s, v, seed) not in done
        ]
        rows = [{k: r[k] for k in r if k not in ("stage", "values")} for r in reused]
        for job in as_completed(jobs):  # each run as it finishes, so a cut-short fit keeps its runs
            rows.append(job.result())
            with open(self.args.out / "runs.jsonl", "a") as f:
                f.write(
                    json.dumps(
                        {
                            "stage": stage,
                            "values": dict(zip([p.key for p in self.params], values, strict=True)),
                            **rows[-1],
                        }
                    )
                    + "\n"
                )
        table = cell_table(rows, laps)
        entry = {
            "stage": stage,
            "values": dict(zip([p.key for p in self.params], values, strict=True)),
            "seeds": seeds,
            "laps": laps,
            "objective": objective(table, self.args.curved_weight),
            "goal": goal(table),
            "table": table,
            "runs": rows,
            "elapsed_s": round(time.perf_counter() - self.t0, 1),
        }
        self.evaluations.append(entry)
        with open(self.progress, "a") as f:
            f.write(json.dumps(entry) + "\n")
        print(
            f"[{entry['elapsed_s']:7.0f} s] {stage:6s} {entry['values']} J={entry['objective']:.1f} "
            f"sum|res|={entry['goal']['sum_abs_residual']:.1f} max|res|={entry['goal']['max_abs_residual']:.1f}",
            flush=True,
        )
        return entry

    def reusable(self) -> list[dict[str, Any]]:
        """Runs not to repeat: --reuse's runs of --reuse-strategies, and every run this fit has made (the final
        evaluation takes the coarse stage's runs at the same values, seed and laps)."""
        given = [r for r in self.reuse if r["strategy"] in self.args.reuse_strategies]
        made = [{**r, "values": e["values"]} for e in self.evaluations for r in e["runs"]]
        return given + made

    def over_budget(self) -> bool:
        return time.perf_counter() - self.t0 > self.args.max_minutes * 60.0

    def search(self) -> dict[str, Any]:
        """Coordinate descent: each parameter in turn over its coarse grid, the others at their best so far; every
        point is scored on all twenty cells (one seed, --coarse-laps laps per run)."""
        a = self.args
        values = {p.key: p.coarse[0] for p in self.params}
        seen: dict[tuple[float, ...], dict[str, Any]] = {}
        best: dict[str, Any] | None = None
        for _ in range(a.sweeps):
            for p in self.params:
                for v in p.coarse:
                    point = tuple(v if q.key == p.key else values[q.key] for q in self.params)
                    if point in seen or self.over_budget():
                        continue
                    seen[point] = self.evaluate(point, [a.seeds[0]], a.coarse_laps, "coarse")
                    if best is None or seen[point]["objective"] < best["objective"]:
                        best = seen[point]
                assert best is not None
                values = dict(best["values"])
        assert best is not None
        return best

    def run(self) -> dict[str, Any]:
        a = self.args
        if a.no_search or not self.params:  # the final evaluation only, at each parameter's first grid value
            values = tuple(p.coarse[0] for p in self.params)
        else:
            best = self.search()
            values = tuple(best["values"][p.key] for p in self.params)
        final = self.evaluate(values, a.seeds, a.laps, "final")
        return {
            "world": world_record({**self.base, **final["values"]}),
            "paper": {
                "track1": {s: PAPER_TRACK1_OOT[s] for s in STRATEGIES},
                "curved": {s: PAPER_CURVED_OOT[s] for s in STRATEGIES},
                "speeds": PAPER_SPEEDS_MPS,
            },
            "free_parameters": [
                {"key": p.key, "name": p.name, "unit": p.unit, "bounds": p.bounds, "coarse_grid": p.coarse}
                for p in self.params
            ],
            "fixed_overrides": self.base,
            "fitted": final["values"],
            "objective": final["objective"],
            "curved_weight": a.curved_weight,
            "goal": final["goal"],
            "table": final["table"],
            "runs": final["runs"],
            "evaluations": len(self.evaluations),
            "search": [
                {k: e[k] for k in ("stage", "values", "seeds", "laps", "objective", "goal", "elapsed_s")}
                for e in self.evaluations
            ],
            "fit_wall_time_s": round(time.perf_counter() - self.t0, 1),
            "jobs": a.jobs,
            "command": " ".join(["python", *sys.argv]),
        }


def prerun(args: argparse.Namespace, pool: ProcessPoolExecutor, params: tuple[FreeParameter, ...]) -> None:
    """One baseline's runs at the first grid values, written as a fit writes them, so a fit started later (e.g.
    once the LEC is trained) takes them with --reuse instead of running them again."""
    values = {p.key: p.coarse[0] for p in params}
    overrides = {**parse_set(args.set or []), **values}
    jobs = [
        pool.submit(run_cell, overrides, args.only, v, seed, args.laps) for seed in args.seeds for v in PAPER_SPEEDS_MPS
    ]
    for job in as_completed(jobs):
        row = job.result()
        with open(args.out / "runs.jsonl", "a") as f:
            f.write(json.dumps({"stage": "final", "values": values, **row}) + "\n")
        print(json.dumps(row), flush=True)


def set_grids(items: list[str], free: tuple[FreeParameter, ...] = FREE_PARAMETERS) -> tuple[FreeParameter, ...]:
    """The free parameters with --grid KEY=V1,...'s coarse grids; an optional parameter named here becomes free."""
    grids = {}
    for item in items:
        key, _, values = item.partition("=")
        grids[key] = tuple(values.split(","))
    known = (*free, *(p for p in OPTIONAL_PARAMETERS if p.key in grids))
    unknown = set(grids) - {p.key for p in known}
    if unknown:
        raise UserError("--grid", f"{sorted(unknown)} is not a free parameter")
    params = []
    for p in known:
        grid = tuple(p.parse(v) for v in grids[p.key]) if p.key in grids else p.coarse
        if not all(p.admits(v) for v in grid):
            raise UserError(f"--grid {p.key}", f"values must lie within {p.bounds}")
        params.append(FreeParameter(p.key, p.name, p.unit, p.bounds, grid, p.kind))
    return tuple(params)


def markdown(rows: list[dict[str, Any]], laps: int) -> str:
    """The residual table (overall and curved, mean and min-max over seeds) of a set of runs, as markdown."""
    table = cell_table(rows, laps)
    g = goal(table)
    lines = [
        "| strategy | m/s | out-of-track, mean (min-max) over seeds | paper | residual | curved (in_curve), "
        "mean | paper | residual | mean speed m/s | seeds |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in STRATEGIES:
        for c in table[s]:
            lines.append(
                f"| {s} | {c['speed']:.2f} | {c['overall']:.1f} ({c['overall_min']:g}-{c['overall_max']:g}) "
                f"| {c['paper']} | {c['residual']:+.1f} | {c['curved']:.1f} | {c['curved_paper']} | "
                f"{c['curved_residual']:+.1f} | {c['mean_speed_mps']:.2f} | {len(c['seeds'])} |"
            )
    lines.append("")
    lines.append(
        f"max |residual| {g['max_abs_residual']:.1f} (goal <= 4), sum |residual| {g['sum_abs_residual']:.1f} "
        f"(goal <= 15), rise 0.25 -> 0.65 m/s: cv {g['rise_0.65_minus_0.25']['cv']:+.1f}, lec "
        f"{g['rise_0.65_minus_0.25']['lec']:+.1f} (goal >= 6); goal met: {g['met']}"
    )
    return "\n".join(lines)


def summarize(path: Path) -> None:
    """Print the residual table of OUT/runs.jsonl (a finished or a cut-short fit): the last stage's runs."""
    runs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    last = runs[-1]
    mine = [r for r in runs if r["stage"] == last["stage"] and r["values"] == last["values"]]
    laps = max(r["laps"] for r in mine)
    cells = {(r["strategy"], r["speed"]) for r in mine}
    print(f"{last['stage']} at {last['values']}: {len(mine)} runs, {len(cells)} of 10 cells")
    if len(cells) == 2 * len(PAPER_SPEEDS_MPS):
        print(markdown(mine, laps))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="folder for progress.jsonl, runs.jsonl and fit.json")
    ap.add_argument("--summarize", type=Path, help="only print the residual table of a runs.jsonl")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--laps", type=int, default=10, help="laps per run in the final evaluation")
    ap.add_argument("--coarse-laps", type=int, default=5, help="laps per run on the coarse grid (scaled to 10)")
    ap.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=[0, 1, 2])
    ap.add_argument("--curved-weight", type=float, default=0.5)
    ap.add_argument("--max-minutes", type=float, default=60.0, help="stop refining after this; the final still runs")
    ap.add_argument("--reuse", type=Path, help="a runs.jsonl whose runs of --reuse-strategies are taken, not re-run")
    ap.add_argument("--reuse-strategies", type=lambda t: t.split(","), default=[])
    ap.add_argument("--no-search", action="store_true", help="only the final evaluation, at the first grid values")
    ap.add_argument("--sweeps", type=int, default=1, help="coordinate-descent passes over the parameters")
    ap.add_argument(
        "--grid",
        action="append",
        default=[],
        help="override a parameter's coarse grid: KEY=V1,V2,... (within its bounds)",
    )
    ap.add_argument("--set", action="append", help="fixed config KEY=VALUE for every run (not a free parameter)")
    ap.add_argument(
        "--only",
        choices=STRATEGIES,
        help="run only this baseline's final cells into OUT/runs.jsonl, for a later fit's --reuse (no fit.json)",
    )
    args = ap.parse_args()
    if args.summarize is not None:
        summarize(args.summarize)
        return
    if args.out is None:
        ap.error("--out is required")
    try:
        params = set_grids(args.grid)
    except UserError as err:  # one line, exit 2
        print(err, file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "progress.jsonl").unlink(missing_ok=True)
    (args.out / "runs.jsonl").unlink(missing_ok=True)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        args.jobs, mp_context=ctx, initializer=_init_worker, initargs=(parse_set(args.set or []),)
    ) as pool:
        if args.only is not None:
            prerun(args, pool, params)
            return
        result = Fit(args, pool, params).run()
    (args.out / "fit.json").write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(result["runs"], args.laps))
    print(
        json.dumps(
            {"fitted": result["fitted"], "goal": result["goal"], "fit_wall_time_s": result["fit_wall_time_s"]}, indent=1
        )
    )


if __name__ == "__main__":
    main()
