"""What a run says about the resource manager, from the DMA's traces: who served RL in each cycle, every offload,
return and failover with its time, T_R and speed onboard vs offloaded, and the nu_MAX in force."""

from __future__ import annotations

from typing import Any

import numpy as np

from deepnncar.stats import percentiles


class OffloadStats:
    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.served_by: list[dict[str, Any]] = []  # runs of consecutive cycles: first/last label, host, pid
        self.pipeline_s: dict[str, list[float]] = {}  # per host ("local" or a fog device)
        self.speed_mps: dict[str, list[float]] = {}
        self.v_max_in_force: dict[str, list[float]] = {}
        self.v_max_mps: float | None = None
        self.pipeline_time_s: float | None = None
        self.host: str | None = None
        self.cycles_without_rl = 0
        self._t0: float | None = None

    def on_trace(self, f: dict[str, Any]) -> None:
        if self._t0 is None:
            self._t0 = float(f["t_tick"])
        if f.get("v_max_mps") is not None:
            self.v_max_mps = float(f["v_max_mps"])
            self.pipeline_time_s = float(f["pipeline_time_s"])
        label = int(f["label"])
        if f.get("rl_event"):
            self.events.append(
                {
                    "t": float(f["t_sent"]),
                    "t_run_s": float(f["t_sent"]) - self._t0,
                    "label": label,
                    "event": f["rl_event"],
                }
            )
        host, pid = f.get("rl_host"), f.get("rl_server_pid")
        if host is None:
            self.cycles_without_rl += 1
            return
        self.host = host
        last = self.served_by[-1] if self.served_by else None
        if last is not None and last["host"] == host and last["pid"] == pid and last["last_label"] == label - 1:
            last["last_label"] = label
            last["cycles"] += 1
        else:
            self.served_by.append(
                {
                    "first_label": label,
                    "last_label": label,
                    "cycles": 1,
                    "host": host,
                    "pid": pid,
                    "t_run_s": float(f["t_sent"]) - self._t0,
                }
            )
        where = "onboard" if host == "local" else "offloaded"
        self.pipeline_s.setdefault(where, []).append(float(f["t_sent"]) - float(f["t_sample"]))
        self.speed_mps.setdefault(where, []).append(float(f["speed_mps"]))
        if self.v_max_mps is not None:
            self.v_max_in_force.setdefault(where, []).append(self.v_max_mps)

    def status(self) -> str:
        if self.host is None and self.v_max_mps is None:
            return ""
        vmax = "-" if self.v_max_mps is None else f"{self.v_max_mps:4.2f} m/s"
        t_r = "-" if self.pipeline_time_s is None else f"{self.pipeline_time_s * 1000:5.1f} ms"
        return f"  RL {self.host or '-'}  nu_MAX {vmax} (T_R p90 {t_r})"

    def report(self) -> dict[str, Any]:
        def mean(v: list[float]) -> float | None:
            return sum(v) / len(v) if v else None

        def median(v: list[float]) -> float | None:
            return float(np.median(v)) if v else None

        return {
            "events": self.events,
            "served_by": self.served_by,
            "cycles_without_rl": self.cycles_without_rl,
            "v_max_mps_last": self.v_max_mps,
            "pipeline_time_s_last": self.pipeline_time_s,
            "by_placement": {
                where: {
                    "cycles": len(self.pipeline_s[where]),
                    "pipeline_ms": percentiles(self.pipeline_s[where], 1000.0),
                    "pipeline_p90_ms": float(np.percentile(self.pipeline_s[where], 90)) * 1000.0,
                    "mean_measured_speed_mps": mean(self.speed_mps[where]),
                    # median: the first cycles after a move still carry the cap of the other placement
                    "median_v_max_mps": median(self.v_max_in_force.get(where, [])),
                }
                for where in self.pipeline_s
            },
        }
