"""Why a blending strategy left the track: per out-of-track event, who steered, who was right, how fast, and what
the reward saw (issue 12, item 7: "which failures DW inherits from which controller, and whether the reward can see
them").

Reads a run's `blend_records` (deepnncar.report.runs.blend_cycles: per cycle W_L, θ_L, θ_C, the applied blend θ_D,
the applied ν, the lane count, and the steering a pure-pursuit driver on the frame's ground truth would have
commanded). For the last `before` cycles that were not STOPs before each event:

- who led: the LEC when the mean W_L >= 0.5, else CV;
- who was right: the controller whose θ was nearer pure pursuit (mean |θ − θ_PP|, duty %); `hindsight_w_lec` is the
  weight in [0, 1] that would have brought the blend nearest pure pursuit over the window (least squares);
- under-steer: the blend turned less than pure pursuit (|θ_D − neutral| < |θ_PP − neutral|) in most cycles;
- the speed: the ν applied (duty % and the reward's m/s), the car's speed and DW's ceiling ν_MAX;
- the reward: t̂ per cycle from the lane count (paper eq. 'reward', r = ν(1 − t̂); deepnncar.rl.agent) against the
  same run's share of cycles with that lane count. If the cycles before events look like all cycles, the reward
  cannot see the failure coming; only the terminal update of the decision that left the track carries it.

Pure pursuit is the simulator's expert (deepnncar.sim.expert), the driver the LEC's data was collected with
(docs/lec.md): a yardstick for "the steering that keeps the car on the track", not the real car's ground truth.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

BEFORE_EVENT_CYCLES = 5  # cycles before an out-of-track event that say who was steering (~0.65 s at 130 ms)


@dataclass(frozen=True)
class Reading:
    """How to read a window: its length, t̂ by lanes seen and the reward's throttle curve (deepnncar.rl.agent's
    QLearningParams), and the neutral steering duty (actuation.neutral_steering_duty)."""

    before: int = BEFORE_EVENT_CYCLES
    t_hats: Mapping[int, float] = field(default_factory=lambda: {0: 10.0, 1: 0.5, 2: 0.0})
    neutral_duty: float = 15.0
    speed_of_duty: Callable[[float], float] | None = None  # ν duty % -> m/s; None: ν in duty % only


def reading_from_config(cfg: Any, before: int = BEFORE_EVENT_CYCLES) -> Reading:
    """The Reading a config implies (its agent's t̂ and reward speed curve, its actuation's neutral)."""
    from deepnncar.units import throttle_duty_to_mps

    agent = cfg.rl.agent
    curve = agent.reward_speed_curve
    return Reading(
        before=before,
        t_hats={0: agent.t_hat_no_lane, 1: agent.t_hat_one_lane, 2: agent.t_hat_two_lanes},
        neutral_duty=cfg.actuation.neutral_steering_duty,
        speed_of_duty=lambda duty: throttle_duty_to_mps(duty, curve),
    )


def event_indices(recs: Sequence[Mapping[str, Any]]) -> list[int]:
    """Indices of the cycles at which the world's out-of-track count rose (the car had just left)."""
    out = []
    for i in range(1, len(recs)):
        now, prev = recs[i].get("out_of_track"), recs[i - 1].get("out_of_track")
        if now is not None and prev is not None and now > prev:
            out.append(i)
    return out


def window_before(recs: Sequence[Mapping[str, Any]], i: int, before: int) -> list[Mapping[str, Any]]:
    """The last `before` cycles before index i that were not STOPs (a STOP steers nothing)."""
    return [r for r in recs[max(0, i - before) : i] if not r["stop"]]


def lanes(rec: Mapping[str, Any]) -> int | None:
    n = rec.get("lane_count")
    return None if n is None else (0 if n <= 0 else min(2, int(n)))


def t_hat_of(rec: Mapping[str, Any], t_hats: Mapping[int, float]) -> float | None:
    """t̂ for the lanes a cycle saw (None without a CV reply)."""
    n = lanes(rec)
    return None if n is None else t_hats[n]


def hindsight_w_lec(window: Sequence[Mapping[str, Any]]) -> float | None:
    """The W_L in [0, 1] minimising Σ(W·θ_L + (1−W)·θ_C − θ_PP)² over the window; None if θ_L = θ_C throughout."""
    a = np.array([r["theta_lec"] - r["theta_cv"] for r in window], dtype=float)
    b = np.array([r["ideal_duty"] - r["theta_cv"] for r in window], dtype=float)
    den = float(a @ a)
    if den < 1e-12:
        return None
    return float(min(1.0, max(0.0, float(a @ b) / den)))


def describe_event(recs: Sequence[Mapping[str, Any]], i: int, how: Reading) -> dict[str, Any] | None:
    """One event's window (see the module's docstring); None without a usable window."""
    window = window_before(recs, i, how.before)
    speed_of_duty, t_hats = how.speed_of_duty, how.t_hats
    full = [r for r in window if r.get("theta_lec") is not None and r.get("theta_cv") is not None]
    if not window:
        return None
    w = float(np.mean([r["w_lec"] for r in window]))
    ev: dict[str, Any] = {
        "index": i,
        "segment": str(recs[i]["segment"]),
        "segments_before": [str(r["segment"]) for r in window],
        "w_lec_before": round(w, 3),
        "led_by": "lec" if w >= 0.5 else "cv",
        "lanes_before": [lanes(r) for r in window],
        "t_hat_before": [t_hat_of(r, t_hats) for r in window],
    }
    nu = [float(r["throttle_duty"]) for r in window if r.get("throttle_duty") is not None]
    if nu:
        ev["nu_duty_before"] = round(float(np.mean(nu)), 4)
        if speed_of_duty is not None:
            ev["nu_mps_before"] = round(float(np.mean([speed_of_duty(v) for v in nu])), 4)
            ev["reward_before"] = [
                None if t is None else round(speed_of_duty(r["throttle_duty"]) * (1.0 - t), 4)
                for r, t in zip(window, ev["t_hat_before"], strict=True)
            ]
    speeds = [r["speed_mps"] for r in window if r.get("speed_mps") is not None]
    if speeds:
        ev["speed_mps_before"] = round(float(np.mean(speeds)), 4)
    if full and all(r.get("ideal_duty") is not None for r in full):
        ev.update(steering_verdict(full, how.neutral_duty))
    return ev


def steering_verdict(window: Sequence[Mapping[str, Any]], neutral_duty: float) -> dict[str, Any]:
    """θ_L, θ_C and the applied blend θ_D against pure pursuit θ_PP over the window (mean |error|, duty %)."""
    th_l = np.array([r["theta_lec"] for r in window], dtype=float)
    th_c = np.array([r["theta_cv"] for r in window], dtype=float)
    th_d = np.array([r["steering_duty"] for r in window], dtype=float)
    th_p = np.array([r["ideal_duty"] for r in window], dtype=float)
    err_l, err_c, err_d = (float(np.mean(np.abs(x - th_p))) for x in (th_l, th_c, th_d))
    under = np.abs(th_d - neutral_duty) < np.abs(th_p - neutral_duty)
    return {
        "theta_lec_before": [round(float(x), 3) for x in th_l],
        "theta_cv_before": [round(float(x), 3) for x in th_c],
        "theta_blend_before": [round(float(x), 3) for x in th_d],
        "theta_pure_pursuit_before": [round(float(x), 3) for x in th_p],
        "err_lec": round(err_l, 3),
        "err_cv": round(err_c, 3),
        "err_blend": round(err_d, 3),
        "nearer_pure_pursuit": "lec" if err_l < err_c else ("cv" if err_c < err_l else "tie"),
        "hindsight_w_lec": hindsight_w_lec(window),
        "under_steer": bool(np.mean(under) > 0.5),
    }


def lane_shares(recs: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Share of a run's non-STOP cycles by lanes seen ("0", "1", "2"): the base rate an event's window is read
    against."""
    counts = Counter(lanes(r) for r in recs if not r["stop"] and lanes(r) is not None)
    total = sum(counts.values())
    return {str(k): counts.get(k, 0) / total for k in (0, 1, 2)} if total else {}


def run_events(outcome: Mapping[str, Any], how: Reading) -> list[dict[str, Any]]:
    """Every usable event of one run, each with the run's seed, set speed (DW: ceiling) and ceiling ν_MAX."""
    recs = outcome.get("blend_records") or []
    out = []
    for i in event_indices(recs):
        ev = describe_event(recs, i, how)
        if ev is None:
            continue
        ev["seed"] = outcome.get("seed")
        ev["set_speed"] = outcome.get("speed")
        ev["ceiling_duty"] = outcome.get("speed_ceiling_pwm")
        out.append(ev)
    return out


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return round(float(np.mean(vals)), 3) if vals else None


def summarise_events(events: Sequence[Mapping[str, Any]], base_lanes: Mapping[str, float]) -> dict[str, Any]:
    """Counts and means over events: who led, who was nearer pure pursuit, whether the leader was the wrong one,
    segments, under-steer, speeds, and the lanes seen before events against the base rate of all cycles."""
    judged = [e for e in events if "nearer_pure_pursuit" in e]
    last_lanes = Counter(str(e["lanes_before"][-1]) for e in events if e["lanes_before"])
    window_lanes = Counter(str(n) for e in events for n in e["lanes_before"] if n is not None)
    n_window = sum(window_lanes.values())
    return {
        "events": len(events),
        "led_by": dict(Counter(e["led_by"] for e in events)),
        "nearer_pure_pursuit": dict(Counter(e["nearer_pure_pursuit"] for e in judged)),
        "led_by_the_farther": sum(
            1 for e in judged if e["nearer_pure_pursuit"] != "tie" and e["led_by"] != e["nearer_pure_pursuit"]
        ),
        "mean_w_lec_before": _mean([e["w_lec_before"] for e in events]),
        "mean_hindsight_w_lec": _mean([e.get("hindsight_w_lec") for e in judged]),
        "mean_err": {k: _mean([e[f"err_{k}"] for e in judged]) for k in ("lec", "cv", "blend")},
        "under_steer": sum(1 for e in judged if e["under_steer"]),
        "segment": dict(Counter(e["segment"] for e in events)),
        "mean_nu_mps_before": _mean([e.get("nu_mps_before") for e in events]),
        "mean_speed_mps_before": _mean([e.get("speed_mps_before") for e in events]),
        "at_ceiling": sum(
            1
            for e in events
            if e.get("ceiling_duty") is not None
            and e.get("nu_duty_before") is not None
            and e["nu_duty_before"] >= e["ceiling_duty"] - 1e-6
        ),
        "lanes_last_cycle": dict(last_lanes),
        "lanes_in_windows_share": {k: v / n_window for k, v in sorted(window_lanes.items())} if n_window else {},
        "lanes_all_cycles_share": dict(base_lanes),
    }


def pooled_lane_shares(outcomes: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """lane_shares over all cycles of all outcomes."""
    recs = [r for o in outcomes for r in (o.get("blend_records") or [])]
    return lane_shares(recs)


def warning_rates(outcomes: Sequence[Mapping[str, Any]], before: int = BEFORE_EVENT_CYCLES) -> dict[str, Any]:
    """Could the reward have seen the events coming? Per lanes seen ("0", "1", "2") over the runs' non-STOP cycles:
    how many there were and the share of them that lay in the `before` cycles before an out-of-track event. t̂ (so the
    reward's factor 1 − t̂) depends on the lane count alone, so these shares are all the warning the reward carries;
    per ground-truth segment too, so that "one lane" is not merely "in a curve"."""
    total: Counter[tuple[str, str]] = Counter()
    warned: Counter[tuple[str, str]] = Counter()
    for o in outcomes:
        recs = o.get("blend_records") or []
        near: set[int] = set()
        for i in event_indices(recs):
            near.update(range(max(0, i - before), i))
        for j, r in enumerate(recs):
            seen = lanes(r)
            if r["stop"] or seen is None:
                continue
            for seg in ("all", str(r["segment"])):
                total[(seg, str(seen))] += 1
                warned[(seg, str(seen))] += int(j in near)
    out: dict[str, Any] = {}
    for key, count in sorted(total.items()):
        out.setdefault(key[0], {})[key[1]] = {
            "cycles": count,
            "before_an_event": warned[key],
            "share": warned[key] / count,
        }
    return out


def steering_errors(outcomes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The base rate the events' errors are read against: over all the runs' cycles that steered with both θ_L and
    θ_C, mean |θ − θ_PP| (duty %) of the LEC, CV and the applied blend, and the share of cycles where CV was nearer."""
    rows = [
        (
            abs(r["theta_lec"] - r["ideal_duty"]),
            abs(r["theta_cv"] - r["ideal_duty"]),
            abs(r["steering_duty"] - r["ideal_duty"]),
        )
        for o in outcomes
        for r in (o.get("blend_records") or [])
        if not r["stop"]
        and r.get("theta_lec") is not None
        and r.get("theta_cv") is not None
        and r.get("ideal_duty") is not None
    ]
    if not rows:
        return {}
    a = np.array(rows, dtype=float)
    return {
        "cycles": len(rows),
        "mean_err": {k: round(float(a[:, j].mean()), 3) for j, k in enumerate(("lec", "cv", "blend"))},
        "cv_nearer_share": round(float(np.mean(a[:, 1] < a[:, 0])), 3),
    }
