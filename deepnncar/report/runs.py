"""The report's lockstep runs: one per (strategy, set speed, track, seed), each independent, optionally in parallel.

A run's outcome is a plain dict (picklable, JSON-able apart from the per-cycle lists, which `for_json` drops):
the evaluation row of `deepnncar.lab.evaluation.evaluate`, plus what the report needs from the cycles.
`summarise_seeds` folds the runs of one (strategy, speed, track) over seeds into mean and min-max.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from deepnncar.atomic import atomic_write
from deepnncar.config import Config
from deepnncar.lab.evaluation import RunSpec
from deepnncar.lab.lockstep import CycleRecord, LockstepResult

BLEND_STRATEGIES = frozenset({"simplex", "fw", "dw"})  # runs whose weights the report tabulates
PER_CYCLE_KEYS = ("speed_samples", "blend_records")


def steering_total_variation(steering_deg: Sequence[float], elapsed_s: float) -> float:
    """Sum of |Δθ| over the run per second of driving (deg/s): how much the wheels are turned back and forth."""
    if len(steering_deg) < 2 or elapsed_s <= 0:
        return 0.0
    return float(np.abs(np.diff(np.asarray(steering_deg, dtype=float))).sum() / elapsed_s)


def blend_record(r: CycleRecord, ideal_duty: float | None = None) -> dict[str, Any]:
    """The fields deepnncar.rl.report's tables and deepnncar.report.failures read, from one cycle."""
    return {
        "w_lec": r.command.w_lec,
        "w_cv": r.command.w_cv,
        "theta_lec": r.outputs.theta_lec,
        "theta_cv": None if r.outputs.cv is None else r.outputs.cv.theta_cv,
        "steering_duty": round(float(r.command.steering_duty), 4),  # θ_D, the blend that was applied
        "throttle_duty": round(float(r.command.throttle_duty), 4),  # ν applied (DW: the agent's own)
        "ideal_duty": None if ideal_duty is None else round(ideal_duty, 4),  # pure pursuit on the frame's truth
        "speed_mps": round(float(r.truth.speed_mps), 4),
        "segment": str(r.truth.segment),
        "stop": r.command.stop,
        "lane_count": None if r.outputs.cv is None else r.outputs.cv.lane_count,
        "out_of_track": r.truth.out_of_track,  # the world's count at the frame: where it rises, the car left
    }


def blend_cycles(cfg: Config, spec: RunSpec, records: Sequence[CycleRecord]) -> list[dict[str, Any]]:
    """Per cycle of a blending run, with the steering a pure-pursuit driver on the ground truth at the frame's time
    would have commanded (the simulator's expert, deepnncar.sim.expert): the yardstick deepnncar.report.failures
    holds θ_L, θ_C and the blend against."""
    from deepnncar.config import resolve_track
    from deepnncar.sim.expert import ExpertParams, PurePursuitExpert
    from deepnncar.sim.track import load_track

    expert = PurePursuitExpert(load_track(resolve_track(spec.track)), ExpertParams(vehicle=cfg.sim.vehicle))
    return [blend_record(r, expert.steering_duty(r.truth)) for r in records]


def summarise_run(cfg: Config, spec: RunSpec, row: dict[str, Any], result: LockstepResult) -> dict[str, Any]:
    """The evaluation row plus per-cycle speeds, steering total variation and (blending strategies) the weights."""
    records = result.records
    steering_deg = [cfg.actuation.steering_to_deg(r.command.steering_duty) for r in records]
    out = dict(row)
    out["steering_tv_deg_per_s"] = steering_total_variation(steering_deg, float(row.get("sim_time_s", 0.0)))
    out["speed_samples"] = [round(float(r.truth.speed_mps), 4) for r in records]
    out["blend_records"] = blend_cycles(cfg, spec, records) if spec.strategy in BLEND_STRATEGIES else []
    return out


def with_seed(cfg: Config, seed: int | None) -> Config:
    """cfg with run.seed = seed (the world's noise, the latency replay); cfg itself for None."""
    if seed is None:
        return cfg
    return cfg.model_copy(update={"run": cfg.run.model_copy(update={"seed": seed})})


def dw_extras(agent: Any) -> dict[str, Any]:
    """What a dw row adds: the ceiling ν_MAX it ran under and the share of its decisions in never-updated states."""
    decisions = int(agent.decisions)
    return {
        "speed_ceiling_pwm": float(agent.speed_ceiling_pwm),
        "decisions": decisions,
        "unvisited_decisions": int(agent.unvisited_decisions),
        "unvisited_share": (agent.unvisited_decisions / decisions) if decisions else None,
    }


def run_one(cfg: Config, spec: RunSpec, seed: int | None = None) -> dict[str, Any]:
    """One lockstep run (loads the LEC / Q-table it needs from cfg); top level so a spawned worker can call it."""
    from deepnncar.build import load_agent, load_lec
    from deepnncar.lab.evaluation import evaluate, run_config

    cfg = with_seed(cfg, seed)
    lec = load_lec(cfg) if spec.strategy in ("lec", "simplex", "fw", "dw") else None
    agent = load_agent(run_config(cfg, spec)) if spec.strategy == "dw" else None
    row, result = evaluate(cfg, spec, lec=lec, agent=agent)
    out = summarise_run(cfg, spec, row, result)
    out["seed"] = cfg.run.seed
    if agent is not None:
        out.update(dw_extras(agent))
    return out


# The code a lockstep run's outcome depends on (the rest of the report only reads outcomes).
RUN_CODE = (
    "build.py",
    "cycle.py",
    "stats.py",
    "lab/lockstep.py",
    "lab/evaluation.py",
    "report/runs.py",
    "sim",
    "runtime",
    "rl",
    "lec",
    "lane_detection.py",
    "simplex.py",
    "strategies.py",
    "decision.py",
    "actuation.py",
    "speed.py",
    "units.py",
    "config.py",
)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def code_hash() -> str:
    """sha256 over the source of RUN_CODE."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in RUN_CODE:
        path = root / name
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def checkout_relative(value: Any, root: Path) -> Any:
    """The config dump with every path inside the checkout written relative to it, so two clones of one commit name
    a run alike (the files the run loads are hashed by content beside it)."""
    if isinstance(value, dict):
        return {k: checkout_relative(v, root) for k, v in value.items()}
    if isinstance(value, list):
        return [checkout_relative(v, root) for v in value]
    if isinstance(value, str) and value.startswith(f"{root}/"):
        return value[len(str(root)) + 1 :]
    return value


def run_key(cfg: Config, spec: RunSpec, seed: int | None, code: str) -> str:
    """Names one run's outcome: config, spec, seed, run code, and the track / LEC / Q-table files the run loads."""
    from deepnncar.config import resolve_track
    from deepnncar.lab.evaluation import run_config
    from deepnncar.paths import project_root

    dump = checkout_relative(run_config(with_seed(cfg, seed), spec).model_dump(mode="json"), project_root().resolve())
    if spec.strategy != "dw":
        dump.pop("rl")  # the agent's settings (e.g. the unvisited-state rule) cannot change a run without it
    # the config names the track; its file can change under the same name (issue 11 re-measured track 1)
    parts: dict[str, Any] = {
        "cfg": dump,
        "laps": spec.laps,
        "code": code,
        "track": sha256_file(resolve_track(spec.track)),
    }
    if spec.strategy in ("lec", "simplex", "fw", "dw"):
        parts["lec"] = sha256_file(Path(cfg.lec.model))
    if spec.strategy == "dw":
        parts["qtable"] = sha256_file(Path(cfg.rl.qtable))
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:32]


class RunCache:
    """Finished outcomes as JSON files named by run_key, so a sweep can be extended (more seeds, more strategies)
    without re-running what is done, and an interrupted one resumed. JSON only, written atomically."""

    def __init__(self, directory: Path, cfg: Config) -> None:
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg
        self.code = code_hash()

    def path(self, spec: RunSpec, seed: int | None) -> Path:
        key = run_key(self.cfg, spec, seed, self.code)
        return self.dir / f"{spec.strategy}-{Path(spec.track).stem}-{spec.speed_mps:.2f}-s{seed}-{key}.json"

    def get(self, spec: RunSpec, seed: int | None) -> dict[str, Any] | None:
        try:
            return json.loads(self.path(spec, seed).read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def put(self, spec: RunSpec, seed: int | None, outcome: dict[str, Any]) -> None:
        atomic_write(self.path(spec, seed), json.dumps(outcome), durable=False)


def run_all(
    cfg: Config,
    specs: Sequence[RunSpec],
    jobs: int = 1,
    on_done: Callable[[RunSpec, dict[str, Any]], None] | None = None,
    seeds: Sequence[int | None] = (None,),
    cache: RunCache | None = None,
    cached_only: bool = False,
) -> list[dict[str, Any]]:
    """Every run of `specs` x `seeds`, in that order; `jobs` > 1 uses that many spawned worker processes. With a
    cache, finished runs are read from it and new ones written to it as they finish; `cached_only` runs nothing
    and returns the cached runs alone (a partial sweep, cells without runs left out)."""
    tasks = [(spec, seed) for spec in specs for seed in seeds]
    results: dict[int, dict[str, Any]] = {}
    todo = []
    for i, (spec, seed) in enumerate(tasks):
        hit = cache.get(spec, seed) if cache is not None else None
        if hit is None:
            todo.append(i)
        else:
            results[i] = hit
            if on_done is not None:
                on_done(spec, hit)

    def finish(i: int, outcome: dict[str, Any]) -> None:
        results[i] = outcome
        if cache is not None:
            cache.put(*tasks[i], outcome)
        if on_done is not None:
            on_done(tasks[i][0], outcome)

    if cached_only:
        todo = []
    if jobs <= 1 or len(todo) <= 1:
        for i in todo:
            finish(i, run_one(cfg, *tasks[i]))
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            futures = {pool.submit(run_one, cfg, *tasks[i]): i for i in todo}
            for future in as_completed(futures):
                finish(futures[future], future.result())
    return [results[i] for i in range(len(tasks)) if i in results]


def for_json(outcome: dict[str, Any]) -> dict[str, Any]:
    """The outcome without its per-cycle lists, with a five-number summary of the speeds instead."""
    out = {k: v for k, v in outcome.items() if k not in PER_CYCLE_KEYS}
    speeds = outcome.get("speed_samples") or []
    out["speed_mps_quantiles"] = (
        None if not speeds else [float(q) for q in np.percentile(np.asarray(speeds), [0, 25, 50, 75, 100])]
    )
    return out


SEED_METRICS = ("out_of_track", "interventions", "mean_speed_mps", "curved_out_of_track", "near_curve_out_of_track")


def seed_metric(row: dict[str, Any], key: str) -> float:
    """A row's figure: its own keys, or the out-of-track events of one ground-truth segment class."""
    if key == "curved_out_of_track":
        return float(row["out_of_track_by_segment"].get("in_curve", 0))
    if key == "near_curve_out_of_track":
        return float(row["out_of_track_by_segment"].get("near_curve", 0))
    return float(row[key])


def spread(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "min": float(a.min()), "max": float(a.max()), "n": int(a.size)}


def summarise_seeds(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per (strategy, speed, track) in first-seen order: seeds, and mean/min/max of SEED_METRICS (and of
    dw's unvisited share) over them."""
    groups: dict[tuple[str, float, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["strategy"], round(float(r["speed"]), 2), r["track"]), []).append(r)
    out = []
    for (strategy, speed, track), rs in groups.items():
        entry: dict[str, Any] = {
            "strategy": strategy,
            "speed": speed,
            "track": track,
            "seeds": [r.get("seed") for r in rs],
            "laps": [int(r["laps"]) for r in rs],
        }
        for key in SEED_METRICS:
            entry[key] = spread([seed_metric(r, key) for r in rs])
        shares = [r["unvisited_share"] for r in rs if r.get("unvisited_share") is not None]
        if shares:
            entry["unvisited_share"] = spread(shares)
        out.append(entry)
    return out
