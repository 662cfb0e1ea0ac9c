"""`deepnncar report`: the paper's experiments in the lockstep simulator -> DIR/report.md, PNG figures, results.json.

Every table and caption puts the paper's number beside ours. Inputs the report cannot produce (the LEC model, the
Q-table, real `up` runs, resource-manager data) are listed when missing; their sections say "not available in
this report" and no number is invented.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deepnncar.atomic import atomic_write
from deepnncar.config import Config
from deepnncar.lab.evaluation import RunSpec
from deepnncar.report import figures, hooks, paper
from deepnncar.report.failures import (
    BEFORE_EVENT_CYCLES,
    Reading,
    event_indices,
    pooled_lane_shares,
    reading_from_config,
    run_events,
    steering_errors,
    summarise_events,
    warning_rates,
    window_before,
)
from deepnncar.report.runs import RunCache, for_json, run_all, summarise_seeds

NOT_AVAILABLE = "_not available in this report_"
ALL_STRATEGIES = ("cv", "lec", "fw", "dw", "simplex")
SECTIONS = (
    "1. Out-of-track vs speed in curved segments",
    "2. Out-of-track vs speed per strategy",
    "3. Speed distributions",
    "4. Pipeline time T_R",
    "5. Ensemble weights per segment",
    "6. Learned weights over theta_L x theta_C",
    "7. Lane-detection precision and recall",
    "8. Resource manager: temperature, offloading",
    "9. Smoothness",
)


@dataclass(frozen=True)
class ReportPlan:
    """What to run. `quick` is the CI-sized version (a few minutes on 2 cores)."""

    out_dir: Path
    quick: bool = False
    tracks: tuple[str, ...] = ("track1", "track3")
    speeds: tuple[float, ...] = paper.PAPER_SPEEDS_MPS
    laps: int = 10
    strategies: tuple[str, ...] = ALL_STRATEGIES
    ld_tracks: tuple[str, ...] = ("track1", "track2", "track3")
    ld_frames: int = 3000
    jobs: int = 2
    seeds: tuple[int, ...] = ()  # world seeds; () = run.seed alone
    cache: Path | None = None  # folder of finished runs (report.runs.RunCache)
    cached_only: bool = False  # build from the cache's runs alone (a partial sweep; missing cells say "-")
    up_reports: tuple[Path, ...] = ()
    forecast: Path | None = None
    monitor_log: Path | None = None
    offload_runs: Path | None = None
    command: str = ""


def make_plan(out_dir: Path, quick: bool = False, extra_tracks: Sequence[str] = (), **kw: Any) -> ReportPlan:
    """`kw` (speeds, laps, seeds, ...) overrides the full or quick sizes."""
    base = kw.pop("tracks", None) or (("track1",) if quick else ("track1", "track3"))
    tracks = tuple(dict.fromkeys(tuple(base) + tuple(extra_tracks)))
    sizes = {"speeds": (0.25, 0.45, 0.65), "laps": 1, "ld_frames": 300} if quick else {}
    return ReportPlan(out_dir=out_dir, quick=quick, tracks=tracks, **{**sizes, **kw})


@dataclass
class Inputs:
    """Which strategies can run, and why the others cannot."""

    runnable: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # one line each: what is missing and what it blocks


def check_inputs(cfg: Config, strategies: Sequence[str]) -> Inputs:
    lec_ok = Path(cfg.lec.model).is_file()
    q_ok = Path(cfg.rl.qtable).is_file()
    inputs = Inputs()
    if not lec_ok:
        blocked = [s for s in strategies if s in ("lec", "fw", "dw", "simplex")]
        if blocked:
            inputs.missing.append(f"LEC model {cfg.lec.model} (blocks {', '.join(blocked)})")
    if lec_ok and not q_ok and "dw" in strategies:
        inputs.missing.append(f"Q-table {cfg.rl.qtable} (blocks dw)")
    for s in strategies:
        needs_lec = s in ("lec", "fw", "dw", "simplex")
        if (needs_lec and not lec_ok) or (s == "dw" and not q_ok):
            continue
        inputs.runnable.append(s)
    return inputs


def _log(msg: str) -> None:
    print(f"[report] {msg}", flush=True)


# ---- experiments from the runs ------------------------------------------------------------------------------------
def _find_all(outcomes: Sequence[dict[str, Any]], strategy: str, speed: float, track: str) -> list[dict[str, Any]]:
    """The runs of one (strategy, set speed, track): one per seed."""
    return [
        o
        for o in outcomes
        if o["strategy"] == strategy and round(o["speed"], 2) == round(speed, 2) and o["track"] == track
    ]


Cell = dict[str, float] | None  # {"mean", "min", "max"} over seeds, None = not run


def _oot_value(o: dict[str, Any], segments: Sequence[str] | None) -> float:
    if segments is None:
        return float(o["out_of_track"])
    return float(sum(int(o["out_of_track_by_segment"].get(g, 0)) for g in segments))


def stat_table(
    outcomes: Sequence[dict[str, Any]],
    strategies: Sequence[str],
    speeds: Sequence[float],
    track: str,
    value: Callable[[dict[str, Any]], float],
) -> dict[str, list[Cell]]:
    """Per strategy per set speed: mean/min/max over the seeds of value(run)."""
    from deepnncar.report.runs import spread

    table: dict[str, list[Cell]] = {}
    for s in strategies:
        found = [_find_all(outcomes, s, v, track) for v in speeds]
        table[s] = [spread([value(o) for o in runs]) if runs else None for runs in found]
    return table


def oot_table(
    outcomes: Sequence[dict[str, Any]],
    strategies: Sequence[str],
    speeds: Sequence[float],
    track: str,
    segments: Sequence[str] | None = None,
) -> dict[str, list[Cell]]:
    """Out-of-track counts per strategy per speed on a track (only the given ground-truth segments, if any)."""
    return stat_table(outcomes, strategies, speeds, track, lambda o: _oot_value(o, segments))


def intervention_table(
    outcomes: Sequence[dict[str, Any]], strategies: Sequence[str], speeds: Sequence[float], track: str
) -> dict[str, list[Cell]]:
    return stat_table(outcomes, strategies, speeds, track, lambda o: float(o["interventions"]))


def speed_table(
    outcomes: Sequence[dict[str, Any]], strategies: Sequence[str], speeds: Sequence[float], track: str
) -> dict[str, list[Cell]]:
    """Mean ground-truth speed (distance / time) per run, over seeds."""
    return stat_table(outcomes, strategies, speeds, track, lambda o: float(o["mean_speed_mps"]))


def means(table: dict[str, list[Cell]]) -> dict[str, list[float | None]]:
    return {s: [None if c is None else c["mean"] for c in row] for s, row in table.items()}


def fmt_cell(c: Cell, digits: int = 1, seeds: int | None = None) -> str:
    """mean [min-max]; a single seed prints its value alone; `n=k` when fewer runs than `seeds` made the cell."""
    if c is None:
        return "-"
    text = f"{c['mean']:.{digits}f}" if c["min"] == c["max"] else f"{c['mean']:.{digits}f} [{c['min']:g}-{c['max']:g}]"
    n = int(c.get("n", 0))
    return text + (f" (n={n})" if seeds is not None and 0 < n < seeds else "")


def _paper_at(values: Sequence[int], speed: float) -> str:
    ref = dict(zip(paper.PAPER_SPEEDS_MPS, values, strict=True))
    v = ref.get(round(speed, 2))
    return "-" if v is None else str(v)


def md_oot_table(
    table: dict[str, list[Cell]],
    speeds: Sequence[float],
    ref: Mapping[str, Sequence[int]],
    speed: dict[str, list[Cell]] | None = None,
    seeds: int | None = None,
) -> str:
    """Cells `mean [min-max]` over seeds, `@ mean speed` when given, `(paper)` where the paper has a figure."""
    head = "| strategy | " + " | ".join(f"{v:.2f} m/s" for v in speeds) + " |"
    lines = [head, "|---|" + "---|" * len(speeds)]
    for s, row in table.items():
        cells = []
        for i, (v, c) in enumerate(zip(speeds, row, strict=True)):
            text = fmt_cell(c, seeds=seeds)
            if speed is not None and speed.get(s) and speed[s][i] is not None:
                text += f" @ {speed[s][i]['mean']:.2f}"  # type: ignore[index]
            cells.append(f"{text} ({_paper_at(ref[s], v)})" if s in ref else text)
        lines.append(f"| {figures.LABELS.get(s, s)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def speed_samples(outcomes: Sequence[dict[str, Any]], track: str) -> dict[str, list[float]]:
    """Per strategy, every cycle's ground-truth speed over all set speeds on the track (moving or not)."""
    out: dict[str, list[float]] = {}
    for o in outcomes:
        if o["track"] == track:
            out.setdefault(o["strategy"], []).extend(o.get("speed_samples") or [])
    return out


def smoothness(outcomes: Sequence[dict[str, Any]], track: str) -> dict[str, dict[str, float]]:
    """Per strategy, the cycle-weighted mean over set speeds of the smoothness measures."""
    acc: dict[str, dict[str, float]] = {}
    for o in outcomes:
        if o["track"] != track:
            continue
        a = acc.setdefault(o["strategy"], {"w": 0.0, "rms": 0.0, "tv": 0.0, "sw": 0.0})
        w = float(o["sim_time_s"])
        a["w"] += w
        a["rms"] += w * o["steering_rate_rms"]
        a["tv"] += w * o["steering_tv_deg_per_s"]
        a["sw"] += w * o["switches_per_min"]
    return {
        s: {
            "steering_rate_rms_deg_s": a["rms"] / a["w"],
            "steering_tv_deg_s": a["tv"] / a["w"],
            "switches_per_min": a["sw"] / a["w"],
        }
        for s, a in acc.items()
        if a["w"] > 0
    }


def blend_records(outcomes: Sequence[dict[str, Any]], strategy: str, track: str) -> list[dict[str, Any]]:
    recs: list[dict[str, Any]] = []
    for o in outcomes:
        if o["strategy"] == strategy and o["track"] == track:
            recs.extend(o.get("blend_records") or [])
    return recs


# ---- the report ---------------------------------------------------------------------------------------------------
class Report:
    """Collects markdown sections, figures and results.json entries."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.parts: list[str] = []
        self.results: dict[str, Any] = {}

    def section(self, title: str) -> None:
        self.parts.append(f"\n## {title}\n")

    def text(self, text: str) -> None:
        """A paragraph (or a whole table): a blank line before it."""
        self.parts.append("\n" + text.rstrip("\n") + "\n")

    def row(self, line: str) -> None:
        """One more line of the table just started with text(header)."""
        self.parts.append(line + "\n")

    def figure(self, path: Path, caption: str) -> None:
        self.parts.append(f"\n![{caption}]({path.name})\n\n*{caption}*\n")

    def markdown(self) -> str:
        return "".join(self.parts)


def _fmt(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def section_oot(rep: Report, plan: ReportPlan, outcomes: list[dict[str, Any]], inputs: Inputs) -> None:
    rep.section(SECTIONS[0])
    ran = [s for s in ("cv", "lec") if s in inputs.runnable]
    track = "track1"
    seeds = _seeds_text(outcomes)
    if not ran or track not in plan.tracks:
        rep.text(NOT_AVAILABLE + " (no cv/lec runs on track1).")
    else:
        table = oot_table(outcomes, ran, plan.speeds, track, segments=("in_curve",))
        near = oot_table(outcomes, ran, plan.speeds, track, segments=("near_curve",))
        rep.results["curved_out_of_track"] = {
            "track": track,
            "speeds": list(plan.speeds),
            "in_curve": table,
            "near_curve": near,
            "paper": paper.PAPER_CURVED_OOT,
        }
        rep.text(
            f"Out-of-track events whose ground-truth segment was `in_curve`, {plan.laps} lap(s) per run on "
            f"{track}, {seeds}; cell = mean [min-max] over seeds (paper). Events in `near_curve` are not "
            "counted here; their means are " + json.dumps(means(near)) + ".\n"
        )
        rep.text(md_oot_table(table, plan.speeds, paper.PAPER_CURVED_OOT, seeds=_n_seeds(plan)))
        fig = figures.oot_bars(
            rep.out_dir / "fig1_curved_oot.png",
            plan.speeds,
            table,
            paper.PAPER_CURVED_OOT,
            f"out-of-track in curved segments, {track}, {plan.laps} lap(s)/run",
            paper.PAPER_SPEEDS_MPS,
        )
        rep.figure(
            fig,
            "Out-of-track occurrences in curved segments vs set speed; bars: our mean over seeds, "
            "whiskers: min-max; black marks the paper's figure 'lecperformance' (CV 0,2,5,8,10; LEC "
            "1,3,3,5,9 at 0.25..0.65 m/s).",
        )
    rep.section(SECTIONS[1])
    rep.results["out_of_track"] = {}
    for track in plan.tracks:
        table = oot_table(outcomes, inputs.runnable, plan.speeds, track)
        speed = speed_table(outcomes, inputs.runnable, plan.speeds, track)
        ref = paper.PAPER_TRACK1_OOT if track == "track1" else {}
        rep.results["out_of_track"][track] = table
        rep.results.setdefault("mean_speed_mps", {})[track] = speed
        note = "(paper, figure 'carsimples')" if ref else "(the paper reports track 1 only)"
        rep.text(
            f"\n**{track}**, {plan.laps} lap(s) per run, {seeds}; cell = out-of-track mean [min-max] over "
            f"seeds @ the strategy's mean speed in m/s {note}. The column is the supervisor's set speed; for "
            "DW it is the ceiling ν_MAX under which the agent picks its own ν.\n"
        )
        rep.text(md_oot_table(table, plan.speeds, ref, speed=speed, seeds=_n_seeds(plan)))
        stalls = intervention_table(outcomes, inputs.runnable, plan.speeds, track)
        rep.results.setdefault("interventions", {})[track] = stalls
        rep.text(
            f"Stall interventions on {track} (the car stopped, e.g. on the OpenCV controller's STOP, and the "
            "supervisor put it back; not counted as out-of-track above, no paper figure), mean [min-max]:\n"
        )
        rep.text(md_oot_table(stalls, plan.speeds, {}, seeds=_n_seeds(plan)))
        curved = oot_table(outcomes, inputs.runnable, plan.speeds, track, segments=("in_curve",))
        rep.results.setdefault("curved_out_of_track_all", {})[track] = curved
        rep.text(f"Of the out-of-track events on {track}, those in `in_curve` segments, mean [min-max]:\n")
        rep.text(md_oot_table(curved, plan.speeds, {}, seeds=_n_seeds(plan)))
        fig = figures.oot_bars(
            rep.out_dir / f"fig2_oot_{Path(track).stem}.png",
            plan.speeds,
            table,
            ref,
            f"out-of-track vs speed, {track}, {plan.laps} lap(s)/run",
            paper.PAPER_SPEEDS_MPS,
        )
        rep.figure(
            fig,
            f"Out-of-track occurrences vs set speed on {track}; bars: mean over seeds, whiskers: "
            "min-max"
            + (
                "; black marks: the paper (CV 2,3,10,12,13; LEC 1,3,4,7,12; FW 0,0,1,3,7; DW 0,0,0,1,3)."
                if ref
                else "; the paper has no figures for this track."
            ),
        )
        fig = figures.oot_bars(
            rep.out_dir / f"fig2_speed_{Path(track).stem}.png",
            plan.speeds,
            speed,
            {},
            f"mean speed vs set speed, {track}",
            paper.PAPER_SPEEDS_MPS,
            ylabel="mean speed (m/s)",
            digits=2,
        )
        rep.figure(
            fig,
            f"Mean speed (distance / time) per run on {track}; bars: mean over seeds, whiskers: min-max. "
            "DW's set speed is a ceiling: it may drive slower.",
        )
    rep.results["goals"] = goals(outcomes, plan)
    rep.text("\n**The goals of the comparison** (computed from the runs above):\n")
    for g in rep.results["goals"]:
        rep.text(f"- {'MET' if g['met'] else 'NOT MET'}: {g['goal']}. {g['detail']}")


def _all_known(values: dict[str, float | None]) -> dict[str, float] | None:
    """The values when none is missing, else None."""
    known = {k: v for k, v in values.items() if v is not None}
    return known if len(known) == len(values) else None


def _n_seeds(plan: ReportPlan) -> int:
    return len(plan.seeds) or 1


def _seeds_text(outcomes: Sequence[dict[str, Any]]) -> str:
    seeds = sorted({seed for o in outcomes if (seed := o.get("seed")) is not None})
    return f"{len(seeds)} seed(s) ({', '.join(str(s) for s in seeds)})" if seeds else "1 seed"


def _mean_at(outcomes: Sequence[dict[str, Any]], strategy: str, speed: float, track: str, key: str) -> float | None:
    runs = _find_all(outcomes, strategy, speed, track)
    return float(np.mean([float(o[key]) for o in runs])) if runs else None


def goals(outcomes: Sequence[dict[str, Any]], plan: ReportPlan) -> list[dict[str, Any]]:
    """The issue's goals, each with the means it was judged on (over seeds); a goal whose runs are missing is not
    met (never met vacuously)."""
    out = []

    def m(s: str, v: float, t: str, key: str = "out_of_track") -> float | None:
        return _mean_at(outcomes, s, v, t, key)

    checks = []
    for v in (0.55, 0.65):
        o = {s: m(s, v, "track1") for s in ("dw", "fw", "cv", "lec")}
        sp = {s: m(s, v, "track1", "mean_speed_mps") for s in ("dw", "cv", "lec")}
        oo, ss = _all_known(o), _all_known(sp)
        met = (
            oo is not None
            and ss is not None
            and oo["dw"] <= oo["fw"] < min(oo["cv"], oo["lec"])
            and ss["dw"] >= max(ss["cv"], ss["lec"])
        )
        checks.append((v, bool(met), o, sp))
    out.append(
        {
            "goal": "paper's ordering on track1 at 0.55 and 0.65 m/s: DW <= FW < min(CV, LEC) out-of-track, and DW's"
            " mean speed >= CV's and LEC's",
            "met": all(c[1] for c in checks),
            "detail": "; ".join(
                f"{v:.2f} m/s: out "
                + ", ".join(f"{k} {_fmt(x, 1)}" for k, x in o.items())
                + ", speed "
                + ", ".join(f"{k} {_fmt(x, 3)}" for k, x in sp.items())
                + (" (met)" if met else " (not met)")
                for v, met, o, sp in checks
            ),
        }
    )
    for track, goal, speeds, bound in (
        ("track3", "on track3 (never explored) DW <= min(CV, LEC) out-of-track at every speed", plan.speeds, None),
        ("track1", "beyond the paper: DW <= 1 out-of-track at 0.65 m/s on track1", (0.65,), 1.0),
        ("track3", "beyond the paper: DW <= 1 out-of-track at 0.65 m/s on track3", (0.65,), 1.0),
    ):
        parts, met = [], True
        for v in speeds:
            dw = m("dw", v, track)
            ref = (
                bound
                if bound is not None
                else min((x for x in (m("cv", v, track), m("lec", v, track)) if x is not None), default=None)
            )
            ok = dw is not None and ref is not None and dw <= ref
            met = met and ok
            parts.append(f"{v:.2f} m/s: DW {_fmt(dw, 1)} vs {_fmt(ref, 1)}")
        out.append({"goal": goal, "met": bool(met and speeds), "detail": "; ".join(parts)})
    return out


def section_speed(rep: Report, plan: ReportPlan, outcomes: list[dict[str, Any]]) -> None:
    rep.section(SECTIONS[2])
    track = plan.tracks[0]
    samples = speed_samples(outcomes, track)
    stats = {
        s: {"mean": float(np.mean(v)), "median": float(np.median(v)), "max": float(np.max(v))}
        for s, v in samples.items()
        if v
    }
    rep.results["speed"] = {"track": track, "stats": stats, "paper_avg_band_mps": paper.PAPER_AVG_SPEED_BAND_MPS}
    if not stats:
        rep.text(NOT_AVAILABLE)
        return
    rep.text(
        f"Ground-truth speed at every cycle, pooled over the set speeds {list(plan.speeds)} m/s and the seeds "
        f"on {track}. For cv/lec/simplex the supervisor's set speed decides and FW varies it by its rule; dw "
        "picks its own ν under the set speed as a ceiling, so the spread of the others reflects the set-speed "
        "sweep. Paper: CV and LEC average 0.29-0.39 m/s, DW the highest.\n"
    )
    rep.text("| strategy | mean (m/s) | median | max | paper |\n|---|---|---|---|---|")
    ref = {"cv": "0.29-0.39 avg", "lec": "0.29-0.39 avg", "fw": "higher than CV/LEC", "dw": "highest"}
    for s, st in stats.items():
        rep.row(
            f"| {figures.LABELS.get(s, s)} | {st['mean']:.3f} | {st['median']:.3f} | {st['max']:.3f} | "
            f"{ref.get(s, '-')} |"
        )
    fig = figures.horizontal_boxes(
        rep.out_dir / "fig3_speed.png",
        samples,
        "speed (m/s)",
        f"speed per cycle, {track}",
        paper_band=paper.PAPER_AVG_SPEED_BAND_MPS,
        band_label="paper CV/LEC average 0.29-0.39 m/s",
    )
    rep.figure(
        fig,
        "Speed distributions per strategy (box: quartiles, whiskers 1.5 IQR); grey band: the paper's "
        "CV/LEC average speed 0.29-0.39 m/s.",
    )


def section_pipeline_time(rep: Report, plan: ReportPlan) -> None:
    rep.section(SECTIONS[3])
    ref = ", ".join(f"{figures.LABELS[k]} {v:.0f} ms" for k, v in paper.PAPER_PIPELINE_TIME_MS.items())
    if not plan.up_reports:
        rep.text(
            f"{NOT_AVAILABLE}: T_R comes from real multi-process runs (`deepnncar up --report FILE`), passed "
            f"with `--up-report FILE ...`; none were given. Lockstep runs charge the paper's T_R ({ref}) as "
            "actuation delay, so measuring it there would only echo the config. Paper means: " + ref + "."
        )
        return
    data = hooks.load_up_reports(plan.up_reports)
    rep.results["pipeline_time_ms"] = data
    rep.text("| strategy | runs | samples | p50 (ms) | p99 (ms) | paper mean (ms) |\n|---|---|---|---|---|---|")
    for s, d in data.items():
        p50 = float(np.median(d["samples"])) if d["samples"] else (float(np.median(d["p50"])) if d["p50"] else None)
        p99 = float(np.percentile(d["samples"], 99)) if d["samples"] else (max(d["p99"]) if d["p99"] else None)
        rep.row(
            f"| {figures.LABELS.get(s, s)} | {len(d['files'])} | {len(d['samples'])} | {_fmt(p50, 1)} | "
            f"{_fmt(p99, 1)} | {_fmt(paper.PAPER_PIPELINE_TIME_MS.get(s), 0)} |"
        )
    path = rep.out_dir / "fig4_pipeline_time.png"
    if all(d["samples"] for d in data.values()):
        fig = figures.horizontal_boxes(
            path,
            {s: d["samples"] for s, d in data.items()},
            "T_R (ms)",
            "pipeline time per cycle, real multi-process runs",
            paper_marks=paper.PAPER_PIPELINE_TIME_MS,
        )
    else:
        fig = figures.marks(
            path,
            data,
            "T_R (ms)",
            "pipeline time p50/p99 per run (no raw samples in the files)",
            paper_marks=paper.PAPER_PIPELINE_TIME_MS,
        )
    rep.figure(fig, f"Pipeline time T_R per strategy from `up` runs; black diamonds: the paper's means ({ref}).")


def failure_diagnosis(
    outcomes: Sequence[dict[str, Any]], how: Reading, strategy: str = "dw"
) -> dict[str, dict[str, Any]]:
    """Per track: deepnncar.report.failures' summary of the strategy's events over all its runs there."""
    by_track: dict[str, list[dict[str, Any]]] = {}
    for o in outcomes:
        if o["strategy"] == strategy and o.get("blend_records"):
            by_track.setdefault(o["track"], []).append(o)
    out = {}
    for t, os_ in by_track.items():
        out[t] = summarise_events([e for o in os_ for e in run_events(o, how)], pooled_lane_shares(os_))
        out[t]["warning_rates"] = warning_rates(os_, how.before)
        out[t]["all_cycles"] = steering_errors(os_)
    return out


def _shares(d: dict[str, float]) -> str:
    return ", ".join(f"{k}: {v:.0%}" for k, v in sorted(d.items())) or "-"


def section_weights(rep: Report, plan: ReportPlan, outcomes: list[dict[str, Any]], inputs: Inputs, cfg: Config) -> None:
    from deepnncar.rl.report import (
        SEGMENT_ORDER,
        format_segment_table,
        format_steering_table,
        segment_weights,
        weights_over_steering,
    )

    track = "track1" if "track1" in plan.tracks else plan.tracks[0]
    rep.section(SECTIONS[4])
    per: dict[str, Any] = {}
    for s in ("dw", "fw"):
        if s not in inputs.runnable:
            continue
        rows = segment_weights(blend_records(outcomes, s, track))
        per[s] = {
            r.segment: {
                "w_lec": r.w_lec,
                "w_cv": r.w_cv,
                "share": r.share,
                "cycles": r.cycles,
                "mean_w_lec": r.mean_w_lec,
            }
            for r in rows
        }
        ref = paper.PAPER_SEGMENT_WEIGHTS[s]
        rep.text(
            f"\n**{s.upper()}** on {track}, all set speeds and seeds pooled (most frequent (W_L, W_C) per "
            "ground-truth segment, its share of the cycles, and the mean W_L); paper: "
            + ", ".join(f"{g} {ref[g][0]:.2f}/{ref[g][1]:.2f}" for g in SEGMENT_ORDER)
            + ".\n"
        )
        rep.text(format_segment_table(rows))
    rep.results["segment_weights"] = {"ours": per, "paper": paper.PAPER_SEGMENT_WEIGHTS}
    inherit = failure_inheritance(outcomes)
    rep.results["dw_failure_inheritance"] = inherit
    if inherit:
        rep.text(
            f"**Who steered when DW left the track** (all its runs; mean W_L over the {BEFORE_EVENT_CYCLES} "
            "cycles before each event: LEC-led when >= 0.5; and the lanes the OpenCV controller reported in the "
            "last cycle before, the only signal the reward r = ν(1 − t̂) has):\n"
        )
        rep.text(
            "| track | events | LEC-led | mean W_L before | lanes seen in the last cycle (count) |\n"
            "|---|---|---|---|---|"
        )
        for t, a in inherit.items():
            rep.row(
                f"| {t} | {a['events']} | {a['lec_led']} | {_fmt(a['mean_w_lec_before'])} | "
                f"{json.dumps(a['lanes_seen_last_cycle'])} |"
            )
    how = reading_from_config(cfg)
    diag = failure_diagnosis(outcomes, how)
    rep.results["dw_failure_diagnosis"] = diag
    if diag:
        rep.text(
            "**DW's events against pure pursuit** (deepnncar.report.failures: over the same cycles, which of θ_L and "
            "θ_C was nearer the steering of a pure-pursuit driver on the ground truth, mean |error| in duty %; "
            "'led by the farther': DW weighted the controller that was farther; hindsight W_L: the weight that would "
            "have tracked pure pursuit best; under-steer: the blend turned less than pure pursuit; lanes seen in "
            "those cycles against all of DW's cycles, which is all the reward r = ν(1 − t̂) sees):\n"
        )
        rep.text(
            "| track | events | nearer: LEC / CV | led by the farther | mean \\|err\\| LEC / CV / blend | "
            "W_L before / hindsight | under-steer | ν before (m/s) | lanes before (share) | lanes, all cycles |\n"
            "|---|---|---|---|---|---|---|---|---|---|"
        )
        for t, d in diag.items():
            near, err = d["nearer_pure_pursuit"], d["mean_err"]
            rep.row(
                f"| {t} | {d['events']} | {near.get('lec', 0)} / {near.get('cv', 0)} | {d['led_by_the_farther']} | "
                f"{_fmt(err['lec'])} / {_fmt(err['cv'])} / {_fmt(err['blend'])} | "
                f"{_fmt(d['mean_w_lec_before'])} / {_fmt(d['mean_hindsight_w_lec'])} | {d['under_steer']} | "
                f"{_fmt(d['mean_nu_mps_before'])} | {_shares(d['lanes_in_windows_share'])} | "
                f"{_shares(d['lanes_all_cycles_share'])} |"
            )
        rep.text(
            f"\nShare of DW's cycles that lay within {how.before} cycles before an event, by lanes seen (t̂ depends on "
            "the lane count alone, so this is all the warning the reward carries; it does not depend on W_L):\n"
        )
        for t, d in diag.items():
            base = d["all_cycles"]
            if base:
                rep.text(
                    f"- {t}, over all {base['cycles']} of DW's cycles that blended: mean |err| LEC / CV / blend "
                    f"{_fmt(base['mean_err']['lec'])} / {_fmt(base['mean_err']['cv'])} / "
                    f"{_fmt(base['mean_err']['blend'])}; CV nearer pure pursuit in {base['cv_nearer_share']:.0%} "
                    "of them."
                )
        rep.text("")
        for t, d in diag.items():
            by = d["warning_rates"].get("all", {})
            rep.text(
                f"- {t}: "
                + "; ".join(f"{n} lane(s): {v['share']:.1%} of {v['cycles']} cycles" for n, v in sorted(by.items()))
            )
    if not per:
        rep.text(NOT_AVAILABLE + " (needs fw/dw runs).")
    else:
        series = {s: [per[s].get(g, {}).get("w_lec") for g in SEGMENT_ORDER] for s in per}
        ref_series = {s: [paper.PAPER_SEGMENT_WEIGHTS[s][g][0] for g in SEGMENT_ORDER] for s in per}
        fig = figures.grouped_bars(
            rep.out_dir / "fig5_segment_weights.png",
            list(SEGMENT_ORDER),
            series,
            ref_series,
            "W_L (W_C = 1 - W_L)",
            f"ensemble weight W_L per segment, {track}",
            ylim=(0.0, 1.05),
        )
        rep.figure(fig, "W_L per segment, DW vs FW; black marks: the paper (DW 0.95/0.85/0.80, FW 0.80 everywhere).")
    rep.section(SECTIONS[5])
    if "dw" not in inputs.runnable:
        rep.text(NOT_AVAILABLE + " (needs dw runs).")
        return
    shares = unvisited_shares(outcomes, plan)
    rep.results["unvisited_share"] = shares
    rep.text(
        "Share of DW's decisions made in a state never updated during exploration (there the unvisited-state "
        "rule decides), mean [min-max] over seeds:\n"
    )
    rep.text(md_oot_table(shares, plan.speeds, {}, seeds=_n_seeds(plan)))
    grid = weights_over_steering(blend_records(outcomes, "dw", track))
    rep.results["weights_over_steering"] = {f"{k[0]:g},{k[1]:g}": v for k, v in grid.items()}
    rep.text(
        f'Most frequent W_L/W_C per (θ_C, θ_L) cell while DW drove {track}; "-" = never visited (as in the '
        "paper's table 'varyweights', where θ_C=20 row reads 0.95/0.05 for θ_L 14-16 falling to 0.80/0.20 for "
        "θ_L 18-20).\n"
    )
    rep.text(format_steering_table(grid))


def unvisited_shares(outcomes: Sequence[dict[str, Any]], plan: ReportPlan) -> dict[str, list[Cell]]:
    """Per track (rows), the dw runs' share of decisions in never-updated states, in % per set speed."""
    out: dict[str, list[Cell]] = {}
    for track in plan.tracks:
        table = stat_table(
            [o for o in outcomes if o.get("unvisited_share") is not None],
            ["dw"],
            plan.speeds,
            track,
            lambda o: round(100.0 * float(o["unvisited_share"]), 1),
        )
        out[f"{track} (%)"] = table["dw"]
    return out


def failure_inheritance(outcomes: Sequence[dict[str, Any]], strategy: str = "dw") -> dict[str, dict[str, Any]]:
    """Per track: DW's out-of-track events, who was steering in the cycles before each (mean W_L: LEC-led when
    >= 0.5), and what the OpenCV controller's lane count, the only thing the reward r = ν(1 - t̂) sees, said in the
    last cycle before (2 lanes: the reward saw nothing wrong)."""
    out: dict[str, dict[str, Any]] = {}
    for o in outcomes:
        if o["strategy"] != strategy:
            continue
        recs = o.get("blend_records") or []
        acc = out.setdefault(o["track"], {"events": 0, "lec_led": 0, "w_lec_before": [], "lanes_before": Counter()})
        for i in event_indices(recs):
            before = window_before(recs, i, BEFORE_EVENT_CYCLES)
            if not before:
                continue
            w = float(np.mean([r["w_lec"] for r in before]))
            acc["events"] += 1
            acc["lec_led"] += int(w >= 0.5)
            acc["w_lec_before"].append(w)
            acc["lanes_before"][str(before[-1].get("lane_count"))] += 1
    return {
        t: {
            "events": a["events"],
            "lec_led": a["lec_led"],
            "mean_w_lec_before": float(np.mean(a["w_lec_before"])) if a["w_lec_before"] else None,
            "lanes_seen_last_cycle": dict(a["lanes_before"]),
        }
        for t, a in out.items()
    }


def section_ld(rep: Report, plan: ReportPlan, cfg: Config) -> None:
    from deepnncar.config import resolve_track
    from deepnncar.lab.ld_accuracy import (
        PAPER_LD,
        SCHEMES,
        TRUTH_CLASSES,
        VIEW_SCHEME,
        format_table,
        lane_detection_accuracy,
    )

    rep.section(SECTIONS[6])
    tracks = [resolve_track(t) for t in dict.fromkeys(plan.ld_tracks + plan.tracks)]
    _log(f"lane detection on {plan.ld_frames} frames")
    ld = lane_detection_accuracy(cfg, tracks, plan.ld_frames, seed=cfg.run.seed)
    rep.results["lane_detection"] = ld
    rep.text(
        f"The pure-pursuit expert drove {', '.join(t.stem for t in tracks)} ({plan.ld_frames} frames in "
        "all, set speed 0.25-0.65 m/s, small seeded steering perturbations); every frame went through the LD "
        "algorithm. 2 lanes = straight, 1 lane = curved, 0 = out (counted wrong). Schemes: near_curve counted "
        "straight (primary), near_curve counted curved, and the segment where the ROI looks "
        f"({ld['roi_look_ahead_m']:.2f} m ahead). Paper: 3000 hand-labelled images.\n"
    )
    for scheme in [*SCHEMES, VIEW_SCHEME]:
        if scheme in ld["schemes"]:
            rep.text("```\n" + format_table(ld, scheme) + "\n```")
    rep.text("Raw counts, ground-truth segment x LD class: " + json.dumps(ld["by_segment"]) + "\n")
    m = ld["schemes"][ld["primary_scheme"]]["classes"]
    series = {
        "precision": [m[c]["precision"] for c in TRUTH_CLASSES],
        "recall": [m[c]["recall"] for c in TRUTH_CLASSES],
    }
    ref = {
        "precision": [PAPER_LD[c]["precision"] for c in TRUTH_CLASSES],
        "recall": [PAPER_LD[c]["recall"] for c in TRUTH_CLASSES],
    }
    fig = figures.grouped_bars(
        rep.out_dir / "fig7_ld_precision_recall.png",
        list(TRUTH_CLASSES),
        series,
        ref,
        "%",
        f"lane detection vs ground truth ({ld['primary_scheme']})",
        ylim=(0, 105),
    )
    rep.figure(
        fig,
        "LD precision and recall per segment class; black marks: the paper's Table 'PR' "
        "(straight P 97.73 / R 87.78, curved P 90.78 / R 93.05).",
    )


def section_resources(rep: Report, plan: ReportPlan) -> None:
    rep.section(SECTIONS[7])
    res: dict[str, Any] = {}
    rep.text("**Temperature forecast vs actual** (paper: MAPE 0.16 % over 1000 predictions).\n")
    if plan.forecast is None:
        rep.text(NOT_AVAILABLE + " (pass `--forecast FILE`: columns actual_c, predicted_c, optional t_s).")
    else:
        f = hooks.load_forecast(plan.forecast)
        mape = hooks.mape_percent(f["actual_c"], f["predicted_c"])
        res["forecast"] = {
            "file": str(plan.forecast),
            "n": len(f["actual_c"]),
            "mape_percent": mape,
            "paper_mape_percent": paper.PAPER_FORECAST_MAPE_PERCENT,
        }
        fig = figures.forecast(
            rep.out_dir / "fig8a_forecast.png",
            f["t_s"],
            f["actual_c"],
            f["predicted_c"],
            mape,
            paper.PAPER_FORECAST_MAPE_PERCENT,
        )
        # persistence (repeat the last reading) on the same rows: the baseline that a forecaster must beat
        persistence = hooks.mape_percent(f["actual_c"][1:], f["actual_c"][:-1]) if len(f["actual_c"]) > 1 else None
        res["forecast"]["persistence_mape_percent"] = persistence
        rep.text(
            f"MAPE {mape:.3f} % over {len(f['actual_c'])} predictions (paper 0.16 %)"
            + (
                f"; persistence, the previous row's actual, {persistence:.3f} % on the same rows."
                if persistence is not None
                else "."
            )
            + " The paper's 0.16 % cannot be recomputed from the authors' own logs: in their NNtemp.csv the "
            '"Predicted" value of each row equals the "Actual" value of the next row '
            "(docs/resource-manager.md)."
        )
        rep.figure(fig, f"Forecast vs actual temperature, MAPE {mape:.2f} % (paper 0.16 %).")
    rep.text("\n**Temperature and offload state over time** (paper: offload trigger 70 °C).\n")
    if plan.monitor_log is None:
        rep.text(NOT_AVAILABLE + " (pass `--monitor-log FILE`: the resource monitor's JSON-lines log).")
    else:
        m = hooks.load_monitor_log(plan.monitor_log)
        res["monitor"] = {
            "file": str(plan.monitor_log),
            "samples": len(m["t_s"]),
            "max_temperature_c": float(m["temperature_c"].max()),
            "offloaded_fraction": float(m["offloaded"].mean()),
        }
        fig = figures.temperature_offload(
            rep.out_dir / "fig8b_temperature_offload.png",
            m["t_s"],
            m["temperature_c"],
            m["offloaded"],
            paper.PAPER_OFFLOAD_TRIGGER_C,
        )
        rep.figure(
            fig,
            "Temperature (left axis) and whether the RL task ran on a fog device (right axis); dashed: "
            "the paper's 70 °C trigger.",
        )
    rep.text("\n**Speed and T_R onboard vs offloaded** (paper: 0.42 vs 0.34 m/s; 130 vs 140 ms).\n")
    if plan.offload_runs is None:
        rep.text(NOT_AVAILABLE + " (pass `--offload-runs FILE`: columns offloaded, speed_mps, pipeline_time_ms).")
    else:
        o = hooks.load_offload_runs(plan.offload_runs)
        res["offload_runs"] = {
            k: {kk: (float(np.mean(vv)) if vv else None) for kk, vv in v.items()} for k, v in o.items()
        }
        rep.text("| state | mean speed (m/s) | paper | mean T_R (ms) | paper |\n|---|---|---|---|---|")
        for k in ("onboard", "offloaded"):
            r = res["offload_runs"][k]
            rep.row(
                f"| {k} | {_fmt(r['speed_mps'], 3)} | {paper.PAPER_OFFLOAD_SPEED_MPS[k]:.2f} | "
                f"{_fmt(r['pipeline_time_ms'], 1)} | {paper.PAPER_OFFLOAD_PIPELINE_TIME_MS[k]:.0f} |"
            )
        for key, unit, refs, name in (
            ("speed_mps", "speed (m/s)", paper.PAPER_OFFLOAD_SPEED_MPS, "speed"),
            ("pipeline_time_ms", "T_R (ms)", paper.PAPER_OFFLOAD_PIPELINE_TIME_MS, "t_r"),
        ):
            data = {k: o[k][key] for k in ("onboard", "offloaded")}
            if any(data.values()):
                fig = figures.horizontal_boxes(
                    rep.out_dir / f"fig8c_offload_{name}.png",
                    data,
                    unit,
                    f"{unit} onboard vs offloaded",
                    paper_marks=refs,
                )
                rep.figure(fig, f"{unit} with the RL task onboard vs offloaded; black diamonds: the paper.")
    rep.results["resources"] = res


def section_smoothness(rep: Report, plan: ReportPlan, outcomes: list[dict[str, Any]]) -> None:
    rep.section(SECTIONS[8])
    track = plan.tracks[0]
    sm = smoothness(outcomes, track)
    rep.results["smoothness"] = {"track": track, "per_strategy": sm}
    if not sm:
        rep.text(NOT_AVAILABLE)
        return
    rep.text(
        f"On {track}, time-weighted over the set speeds. Steering in degrees; RMS of the steering rate, total "
        "variation Σ|Δθ| per second, and changes of the controller in charge per minute. The paper gives no "
        "number; its claim is that blending avoids the sudden transitions of switching.\n"
    )
    rep.text("| strategy | steering-rate RMS (deg/s) | total variation (deg/s) | switches/min |\n|---|---|---|---|")
    for s, v in sm.items():
        rep.row(
            f"| {figures.LABELS.get(s, s)} | {v['steering_rate_rms_deg_s']:.1f} | {v['steering_tv_deg_s']:.1f} "
            f"| {v['switches_per_min']:.1f} |"
        )
    names = list(sm)
    fig = figures.grouped_bars(
        rep.out_dir / "fig9_smoothness.png",
        [figures.LABELS.get(s, s) for s in names],
        {
            "steering-rate RMS": [sm[s]["steering_rate_rms_deg_s"] for s in names],
            "total variation": [sm[s]["steering_tv_deg_s"] for s in names],
        },
        {},
        "deg/s",
        f"steering smoothness, {track} (the paper gives no figure)",
    )
    rep.figure(fig, "Steering smoothness per strategy (lower is smoother); no paper figure to compare with.")


def build_report(cfg: Config, plan: ReportPlan, log: Callable[[str], None] = _log) -> dict[str, Any]:
    """Run everything in `plan`, write report.md, figures and results.json into plan.out_dir; returns results."""
    from tqdm import tqdm

    t0 = time.monotonic()
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    inputs = check_inputs(cfg, plan.strategies)
    for line in inputs.missing:
        log(f"missing input: {line}")
    specs = [RunSpec(s, v, t, plan.laps) for t in plan.tracks for s in inputs.runnable for v in plan.speeds]
    seeds = plan.seeds or (cfg.run.seed,)
    log(
        f"{len(specs) * len(seeds)} lockstep runs ({', '.join(inputs.runnable)} x {len(plan.speeds)} speeds x "
        f"{len(plan.tracks)} tracks x {len(seeds)} seed(s), {plan.laps} lap(s) each), {plan.jobs} worker(s)"
    )
    with tqdm(total=len(specs) * len(seeds), unit="run", desc="report") as bar:

        def done(spec: RunSpec, outcome: dict[str, Any]) -> None:
            bar.set_postfix_str(
                f"{spec.strategy} {spec.speed_mps:.2f} m/s {spec.track} seed {outcome['seed']}: "
                f"{outcome['out_of_track']} out"
            )
            bar.update(1)

        cache = RunCache(plan.cache, cfg) if plan.cache is not None else None
        outcomes = run_all(
            cfg, specs, jobs=plan.jobs, on_done=done, seeds=seeds, cache=cache, cached_only=plan.cached_only
        )
    rep = Report(plan.out_dir)
    mode = "quick (CI-sized)" if plan.quick else "full"
    rep.text("# DeepNNCar: the paper's experiments in the simulator\n")
    rep.text(
        f"Generated by `{plan.command or 'deepnncar report'}` ({mode}; lockstep simulator, world seeds "
        f"{', '.join(str(x) for x in seeds)}). Every table shows our figure beside the paper's; figures mark "
        "the paper's numbers in black. Out-of-track events are counted by the simulator's supervisor (the "
        "paper's human).\n"
    )
    rep.text("**Inputs missing:** " + ("; ".join(inputs.missing) if inputs.missing else "none") + ".")
    rep.text(
        f"Strategies run: {', '.join(inputs.runnable) or 'none'}; tracks {', '.join(plan.tracks)}; "
        f"set speeds {', '.join(f'{v:.2f}' for v in plan.speeds)} m/s (for DW the ceiling ν_MAX under "
        f"which it picks its own ν); {plan.laps} lap(s) per run; {len(seeds)} seed(s) per cell"
        + (
            " planned; built from the runs in the cache alone, a cell with fewer says n=k and `-` = not run."
            if plan.cached_only
            else "."
        )
    )
    section_oot(rep, plan, outcomes, inputs)
    section_speed(rep, plan, outcomes)
    section_pipeline_time(rep, plan)
    section_weights(rep, plan, outcomes, inputs, cfg)
    section_ld(rep, plan, cfg)
    section_resources(rep, plan)
    section_smoothness(rep, plan, outcomes)
    elapsed = time.monotonic() - t0
    rep.text(f"\n---\nWall time {elapsed:.0f} s.")
    results = {
        "command": plan.command,
        "quick": plan.quick,
        "seed": cfg.run.seed,
        "elapsed_s": elapsed,
        "inputs": {"runnable": inputs.runnable, "missing": inputs.missing},
        "plan": {
            "tracks": list(plan.tracks),
            "speeds": list(plan.speeds),
            "laps": plan.laps,
            "ld_frames": plan.ld_frames,
            "seeds": list(seeds),
        },
        "runs": [for_json(o) for o in outcomes],
        "summary": summarise_seeds(outcomes),
        "experiments": rep.results,
    }
    atomic_write(plan.out_dir / "report.md", rep.markdown())
    atomic_write(plan.out_dir / "results.json", json.dumps(results, indent=2, default=_json_default) + "\n")
    log(f"wrote {plan.out_dir / 'report.md'} and results.json in {elapsed:.0f} s")
    return results


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple | Path):
        return list(x) if isinstance(x, tuple) else str(x)
    raise TypeError(f"cannot serialise {type(x).__name__}")
