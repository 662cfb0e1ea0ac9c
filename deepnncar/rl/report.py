"""Tables like the paper's, from per-cycle records, and the Q-table's coverage.

A record is a mapping with at least w_lec, w_cv, theta_lec, theta_cv, segment (ground truth: "straight",
"near_curve", "in_curve", ...). Records with stop=True, or a missing weight, are skipped: a stop is not a blend.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from deepnncar.rl.qtable import Discretisation, QTable

if TYPE_CHECKING:
    from deepnncar.decision import Command, ControllerOutputs
    from deepnncar.rl.agent import QLearningParams
    from deepnncar.sim.world import GroundTruth

SEGMENT_ORDER = ("straight", "near_curve", "in_curve")
UNVISITED = "-"


@dataclass(frozen=True)
class SegmentWeights:
    segment: str
    w_lec: float  # the most frequent (W_L, W_C) in the segment
    w_cv: float
    share: float  # fraction of the segment's cycles at that pair
    cycles: int
    mean_w_lec: float = float("nan")  # W_L averaged over the segment's cycles


@dataclass(frozen=True)
class Coverage:
    visited_pairs: int
    total_pairs: int
    visited_states: int
    total_states: int

    @property
    def fraction(self) -> float:
        """Visited state-action pairs / all pairs."""
        return self.visited_pairs / self.total_pairs if self.total_pairs else 0.0

    @property
    def state_fraction(self) -> float:
        return self.visited_states / self.total_states if self.total_states else 0.0


def _blend_records(records: Iterable[Mapping[str, Any]]) -> Iterable[Mapping[str, Any]]:
    for r in records:
        if r.get("stop") or r.get("w_lec") is None or r.get("w_cv") is None:
            continue
        yield r


def _pair(r: Mapping[str, Any]) -> tuple[float, float]:
    return round(float(r["w_lec"]), 2), round(float(r["w_cv"]), 2)


def _most_common(counter: Counter[tuple[float, float]]) -> tuple[tuple[float, float], int]:
    # Ties go to the larger W_L, then deterministic.
    return max(counter.items(), key=lambda kv: (kv[1], kv[0]))


def segment_weights(records: Iterable[Mapping[str, Any]]) -> list[SegmentWeights]:
    """Most frequent (W_L, W_C) per ground-truth segment and its share; paper's segments first, others after."""
    counters: dict[str, Counter[tuple[float, float]]] = {}
    for r in _blend_records(records):
        counters.setdefault(str(r.get("segment")), Counter())[_pair(r)] += 1
    order = [s for s in SEGMENT_ORDER if s in counters] + sorted(s for s in counters if s not in SEGMENT_ORDER)
    out = []
    for seg in order:
        c = counters[seg]
        (w_lec, w_cv), n = _most_common(c)
        total = sum(c.values())
        mean = sum(w * k for (w, _), k in c.items()) / total
        out.append(SegmentWeights(seg, w_lec, w_cv, n / total, total, mean))
    return out


def weights_over_steering(
    records: Iterable[Mapping[str, Any]], discretisation: Discretisation | None = None
) -> dict[tuple[float, float], tuple[float, float] | None]:
    """Most frequent (W_L, W_C) per (θ_C level, θ_L level) cell of the grid; None where no cycle fell (paper "-")."""
    d = discretisation or Discretisation.paper()
    counters: dict[tuple[int, int], Counter[tuple[float, float]]] = {}
    for r in _blend_records(records):
        if r.get("theta_lec") is None or r.get("theta_cv") is None:
            continue
        key = (d.theta_cv_index(float(r["theta_cv"])), d.theta_lec_index(float(r["theta_lec"])))
        counters.setdefault(key, Counter())[_pair(r)] += 1
    grid: dict[tuple[float, float], tuple[float, float] | None] = {}
    for ic, thc in enumerate(d.theta_cv_levels):
        for il, thl in enumerate(d.theta_lec_levels):
            c = counters.get((ic, il))
            grid[(thc, thl)] = None if c is None else _most_common(c)[0]
    return grid


def format_segment_table(rows: list[SegmentWeights]) -> str:
    lines = ["| segment | W_L | W_C | share | cycles | mean W_L |", "|---|---|---|---|---|---|"]
    lines += [
        f"| {r.segment} | {r.w_lec:.2f} | {r.w_cv:.2f} | {r.share:.0%} | {r.cycles} | {r.mean_w_lec:.2f} |"
        for r in rows
    ]
    return "\n".join(lines)


def format_steering_table(
    grid: dict[tuple[float, float], tuple[float, float] | None], discretisation: Discretisation | None = None
) -> str:
    """Rows θ_C high to low (as the paper's table), columns θ_L; cells "W_L/W_C" or "-"."""
    d = discretisation or Discretisation.paper()
    header = "| θ_C \\ θ_L | " + " | ".join(f"{thl:g}" for thl in d.theta_lec_levels) + " |"
    lines = [header, "|" + "---|" * (len(d.theta_lec_levels) + 1)]
    for thc in reversed(d.theta_cv_levels):
        cells = []
        for thl in d.theta_lec_levels:
            w = grid.get((thc, thl))
            cells.append(UNVISITED if w is None else f"{w[0]:.2f}/{w[1]:.2f}")
        lines.append(f"| {thc:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def coverage(table: QTable) -> Coverage:
    """Visited state-action pairs (at least one Bellman update) out of all, and the same for states."""
    visited_states = table.visited_states()
    return Coverage(
        visited_pairs=int((table.visits > 0).sum()),
        total_pairs=int(table.visits.size),
        visited_states=int(visited_states.sum()),
        total_states=int(visited_states.size),
    )


# ----- per-cycle rows from the lockstep simulator, and the tables from them -------------------------------------


class CycleRecord(Protocol):
    """What a row needs of one lockstep cycle (deepnncar/lab/lockstep.py's record; the lab imports this, not back)."""

    @property
    def t_s(self) -> float: ...
    @property
    def label(self) -> int: ...
    @property
    def outputs(self) -> ControllerOutputs: ...
    @property
    def command(self) -> Command: ...
    @property
    def truth(self) -> GroundTruth: ...


def cycle_row(record: CycleRecord) -> dict[str, Any]:
    """One lockstep cycle as a flat JSON-safe row: the weights and ν sent, both steering outputs, the lanes seen and
    the ground-truth segment (for `segment_weights` / `weights_over_steering`, or a --log FILE.jsonl line)."""
    out, cmd, truth = record.outputs, record.command, record.truth
    cv = out.cv
    return {
        "t": record.t_s,
        "label": record.label,
        "w_lec": cmd.w_lec,
        "w_cv": cmd.w_cv,
        "speed_pwm": cmd.throttle_duty,
        "steering_duty": cmd.steering_duty,
        "theta_lec": out.theta_lec,
        "theta_cv": None if cv is None else cv.theta_cv,
        "lane_count": None if cv is None else cv.lane_count,
        "stop": cmd.stop,
        "source": cmd.source,
        "segment": str(truth.segment),
        "speed_mps": truth.speed_mps,
    }


def segment_table_from_records(records: Iterable[CycleRecord]) -> list[SegmentWeights]:
    """The paper's ensemble-weights-per-segment table from lockstep records (format with format_segment_table)."""
    return segment_weights(cycle_row(r) for r in records)


def steering_table_from_records(
    records: Iterable[CycleRecord], discretisation: Discretisation | None = None
) -> dict[tuple[float, float], tuple[float, float] | None]:
    """The paper's weights-over-θ_L×θ_C table from lockstep records (format with format_steering_table)."""
    return weights_over_steering((cycle_row(r) for r in records), discretisation)


# ----- what a learned table does --------------------------------------------------------------------------------

GREEDY_WALK_STEPS = 40  # about 5 s of DW cycles at the paper's 130 ms: W_L crosses its whole range (20 steps)


def weights_from_table(
    table: QTable, params: QLearningParams, steps: int = GREEDY_WALK_STEPS
) -> dict[tuple[float, float], tuple[float, float] | None]:
    """The weights the greedy policy settles at per (θ_C, θ_L) cell, like the paper's learned-weights table.

    For each cell, exploit the table from the start state (params.w_lec_initial, params.speed_pwm_initial) with
    θ_L, θ_C held for `steps` decisions ("the agent starts moving towards the appropriate weights", paper section
    'Exploitation'), unvisited states following params.unvisited_rule; report the (W_L, W_C) reached. None ("-")
    where no state of the cell was ever updated during exploration.
    """
    from deepnncar.rl.agent import QLearningAgent

    d = table.discretisation
    visited = np.any(table.visited_states(), axis=(0, 1))  # (n_thl, n_thc)
    agent = QLearningAgent(params, table, np.random.default_rng(0), learning=False)
    grid: dict[tuple[float, float], tuple[float, float] | None] = {}
    for ic, thc in enumerate(d.theta_cv_levels):
        for il, thl in enumerate(d.theta_lec_levels):
            if not visited[il, ic]:
                grid[(thc, thl)] = None
                continue
            agent.reset()
            out = None
            for _ in range(steps):
                out = agent.decide(thl, thc, 2)
            w = agent.w_lec if out is None else out.w_lec
            grid[(thc, thl)] = (round(w, 2), round(1.0 - w, 2))
    return grid
