"""Fog-device selection by ping latency (paper, 'Fog Device Selection and Task Offloading', Table 'FogTable').

The RM pings every known fog device every 10 s. Every 30 s it averages each device's latest three pings and
selects the device with the lowest average. Devices are known in advance (no online discovery, as in the paper).
Pure: ping results and times come in as values; the pinging itself lives in the RM actor.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field


class FogDevice(BaseModel):
    """A fog device the RL task can be offloaded to."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(..., min_length=1, description="device name used in logs and the selection table")
    address: str = Field(
        ..., min_length=1, description="ZMQ endpoint of the device's offloaded task, e.g. tcp://host:port"
    )


@dataclass(frozen=True)
class FogSelectionRow:
    """One selection round, like a row of the paper's Table 'FogTable'."""

    t_s: float
    latencies_ms: dict[str, tuple[float | None, ...]]  # the last `window` pings per device, oldest first
    averages_ms: dict[str, float | None]  # None: not eligible (a timeout, too few or stale pings)
    selected: str | None


@dataclass(frozen=True)
class _Ping:
    t_s: float
    latency_ms: float | None


class FogSelector:
    """Select the fog device with the lowest average of its last `window` pings, re-evaluated every `select_after_s`.

    A device is eligible only when its last `window` pings all answered and the newest is fresh (not older than
    two ping periods). The selection is re-evaluated at each period boundary (counted from the first ping), and at
    once when the selected device stops being eligible, so a dead device is never handed to the offload policy.
    """

    def __init__(
        self,
        devices: list[FogDevice],
        ping_period_s: float = 10.0,
        select_after_s: float = 30.0,
        window: int = 3,
        history_rows: int = 100,
    ) -> None:
        if ping_period_s <= 0 or select_after_s <= 0 or window < 1:
            raise ValueError("ping_period_s and select_after_s must be > 0 and window >= 1")
        names = [d.name for d in devices]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate fog device names in {names}")
        self.devices = {d.name: d for d in devices}
        self._ping_period_s = ping_period_s
        self._select_after_s = select_after_s
        self._window = window
        self._pings: dict[str, deque[_Ping]] = {n: deque(maxlen=window) for n in names}
        self._t0: float | None = None
        self._round = 0  # index of the last evaluated period boundary
        self._selected: str | None = None
        self._rows: deque[FogSelectionRow] = deque(maxlen=history_rows)

    def record_ping(self, name: str, latency_ms: float | None, t_s: float) -> None:
        """Record one ping result; None means timeout/unreachable. Unknown names raise KeyError."""
        if name not in self._pings:
            raise KeyError(f"unknown fog device {name!r}")
        if latency_ms is not None and not (math.isfinite(latency_ms) and latency_ms >= 0):
            latency_ms = None  # a garbage measurement is no evidence the device answers
        if self._t0 is None:
            self._t0 = t_s
        self._pings[name].append(_Ping(t_s, latency_ms))

    def select(self, t_s: float) -> str | None:
        """The selected device at time t_s, or None (before the first period ends, or nothing eligible)."""
        if self._t0 is None:
            return None
        boundary = int((t_s - self._t0) // self._select_after_s)
        if boundary >= 1 and boundary > self._round:
            self._round = boundary
            self._evaluate(t_s)
        elif self._selected is not None and self._average(self._selected, t_s) is None:
            self._evaluate(t_s)  # the selected device timed out or went stale: reselect now
        return self._selected

    def table(self) -> list[FogSelectionRow]:
        """The selection rounds so far (most recent last, bounded)."""
        return list(self._rows)

    def _evaluate(self, t_s: float) -> None:
        averages = {name: self._average(name, t_s) for name in self._pings}
        eligible = {n: a for n, a in averages.items() if a is not None}
        # ties go to the device listed first, so the choice is deterministic
        self._selected = min(eligible, key=lambda n: eligible[n]) if eligible else None
        latencies = {n: tuple(p.latency_ms for p in q) for n, q in self._pings.items()}
        self._rows.append(
            FogSelectionRow(t_s=t_s, latencies_ms=latencies, averages_ms=averages, selected=self._selected)
        )

    def _average(self, name: str, t_s: float) -> float | None:
        pings = self._pings[name]
        if len(pings) < self._window or any(p.latency_ms is None for p in pings):
            return None
        if t_s - pings[-1].t_s > 2.0 * self._ping_period_s:
            return None
        return sum(p.latency_ms for p in pings if p.latency_ms is not None) / len(pings)


def format_table(rows: list[FogSelectionRow], decimals: int = 2) -> str:
    """The rows as a plain-text table like the paper's (one line per round) for logs."""
    lines = []
    for row in rows:
        cells = []
        for name, lat in row.latencies_ms.items():
            pings = "/".join("timeout" if v is None else f"{v:.1f}" for v in lat)
            avg = row.averages_ms.get(name)
            cells.append(f"{name} [{pings}] avg={'-' if avg is None else f'{avg:.{decimals}f}'}")
        lines.append(f"t={row.t_s:.1f}s  " + "  ".join(cells) + f"  selected={row.selected or '-'}")
    return "\n".join(lines)
