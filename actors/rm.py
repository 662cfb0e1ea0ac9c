"""The resource manager actor (paper section 'Resource Management'): monitors CPU % and temperature, forecasts the
temperature, pings and selects fog devices, decides where the RL task runs (`rm.offload`), and sends the speed cap
nu_MAX = d_S / T_R to the DMA (`rm.vmax`). The task moves themselves are carried out by the DMA's router
(deepnncar/resources/rl_router.py). On the simulated HAL it also heats the world's thermal model with the CPU load
the stack's own processes put on this machine, scaled to a Pi 3.
"""

from __future__ import annotations

import logging
import math
import os
import time
from pathlib import Path

import msgspec
import psutil

from deepnncar import paths
from deepnncar.config import Config
from deepnncar.hal.factory import open_thermometer
from deepnncar.messages import CpuLoad, Offload, RlControl, Vmax
from deepnncar.messaging.bus import Bus, Requester
from deepnncar.resources.fog import FogSelector, format_table
from deepnncar.resources.fog_link import device_bus
from deepnncar.resources.forecaster import Forecaster
from deepnncar.resources.monitor import ResourceSample, SampleLog, read_cpu_percent
from deepnncar.resources.offload import OffloadPolicy
from deepnncar.resources.speed_cap import PipelineTimeWindow
from deepnncar.runtime.process_config import names_where
from deepnncar.runtime.process_start import actor_name, is_zygote

from .base import ActorContext

NOT_ON_CAR = names_where(lambda a: not a.on_car)  # the simulated world is not software of the car

POLL_MS = 20


class StackLoad:
    """CPU used by the stack's processes (the supervisor and its actors, not the simulated world), as a Pi 3 load.

    psutil's per-process cpu_percent is % of one core of this machine; a Pi 3 core is `scale` times slower and the
    Pi has `cores` of them, so the Pi's utilisation is sum(cpu%) / 100 * scale / cores, clamped to [0, 1]."""

    def __init__(self, scale: float, cores: int) -> None:
        self.scale = scale
        self.cores = cores
        self._procs: dict[int, psutil.Process] = {}
        self.last_percent: dict[str, float] = {}

    def _refresh(self) -> None:
        try:
            parent = psutil.Process(os.getppid())
            if is_zygote(parent):  # forked actors' parent; the supervisor is its parent
                parent = parent.parent() or parent
            procs = [parent, *parent.children(recursive=True)]
        except psutil.Error:
            procs = [psutil.Process()]
        alive = {}
        for p in procs:
            try:
                if actor_name(p) in NOT_ON_CAR:
                    continue
            except psutil.Error:
                continue
            alive[p.pid] = self._procs.get(p.pid, p)
            if p.pid not in self._procs:
                p.cpu_percent(None)  # start its counter; the first reading would be 0
        self._procs = alive

    def pi_load(self) -> float:
        self._refresh()
        total = 0.0
        self.last_percent = {}
        for pid, p in self._procs.items():
            try:
                pct = p.cpu_percent(None)
            except psutil.Error:
                continue
            total += pct
            self.last_percent[str(pid)] = pct
        return min(1.0, max(0.0, total / 100.0 * self.scale / self.cores))


class FogPinger:
    """A control-link requester per fog device; ping = one `rl_control` op "ping" round trip."""

    def __init__(self, cfg: Config, runtime_dir: Path, log: logging.Logger) -> None:
        self.timeout_s = cfg.rm.fog_ping_timeout_s
        self.links: dict[str, tuple[Bus, Requester]] = {}
        for d in cfg.rm.fog_devices:
            bus = device_bus(runtime_dir, "rm", log, d, Path(cfg.rm.keys_dir))
            self.links[d.name] = (bus, bus.requester("fog.control"))
        self._label = 0

    def ping(self, name: str) -> float | None:
        self._label += 1
        t0 = time.monotonic()
        reply = self.links[name][1].request(RlControl(op="ping", label=self._label, t_request=t0), self.timeout_s)
        return None if reply is None else (time.monotonic() - t0) * 1000.0

    def close(self) -> None:
        for bus, _ in self.links.values():
            bus.close()


def monitor_period_wall_s(cfg: Config) -> float:
    """The monitor period in wall-clock seconds: on the simulated HAL thermal time runs `time_scale` times faster,
    and the forecaster was trained on 30 s of thermal time, so the RM samples every 30 s of thermal time."""
    scale = cfg.sim.thermal.time_scale if cfg.hal == "sim" else 1.0
    return cfg.rm.monitor_period_s / scale


def link_failed(event: str | None) -> bool:
    """Whether a trace's rl_event reports that the fog link failed: a failover, or a move that failed (the
    router's event texts; several events in one trace are joined with "; ")."""
    parts = (event or "").split("; ")
    return any(p.startswith("failover:") or p.split(":")[0].endswith(" failed") for p in parts)


def transition_decision(policy: OffloadPolicy, epoch: int, forecast: float, temp: float | None, now: float) -> Offload:
    """The rm.offload message for the policy's last transition."""
    tr = policy.last_transition
    assert tr is not None
    reason = tr.reason if temp is None else f"{tr.reason} (T {temp:.2f} °C)"
    return Offload(
        state=tr.state,
        device=policy.device,
        epoch=epoch,
        reason=reason[:200],
        t=now,
        forecast_c=forecast if math.isfinite(forecast) else None,
        temperature_c=temp,
    )


def main(ctx: ActorContext) -> None:
    cfg = ctx.config
    rm = cfg.rm
    bus = ctx.bus
    sim = cfg.hal == "sim"
    time_scale = cfg.sim.thermal.time_scale if sim else 1.0
    thermometer = open_thermometer(cfg, bus, ctx.log)
    forecaster = Forecaster.load(paths.models_dir() / rm.forecaster_model)
    selector = FogSelector(list(rm.fog_devices), rm.fog_ping_period_s, rm.fog_select_after_s, rm.fog_window)
    policy = OffloadPolicy(rm.offload)
    window = PipelineTimeWindow(rm.pipeline_window, rm.pipeline_percentile)
    pinger = FogPinger(cfg, ctx.runtime_dir, ctx.log)
    traces = bus.subscriber("dma.trace")
    vmax_pub = bus.publisher("rm.vmax")
    offload_pub = bus.publisher("rm.offload")
    load_push = bus.pusher("world.cpu_load") if sim else None
    stack = StackLoad(rm.pi3_cpu_scale, rm.pi3_cores)
    samples_log = SampleLog(rm.sample_log) if rm.sample_log else None
    read_cpu_percent()  # starts psutil's system-wide counter (the car's CPU % on the real HAL)
    t0 = time.monotonic()
    period = monitor_period_wall_s(cfg)
    history: list[ResourceSample] = []
    last_ok: dict[str, float] = {}  # device -> time of its last answered ping
    failed_at: dict[str, float] = {}  # device -> time the DMA reported a failover away from it
    epoch = 0
    decision = Offload(state="onboard", epoch=0, reason="start", t=t0)
    pi_load = 0.0
    last_forecast = float("nan")
    next_sample, next_ping, next_cpu, next_vmax, next_pub = t0 + period, t0, t0, t0, t0
    last_rows = 0

    def healthy(name: str | None) -> bool:
        if name is None or name not in last_ok:
            return False
        return last_ok[name] > failed_at.get(name, -1.0)

    try:
        while not ctx.stopping:
            for msg in iter(lambda: traces.recv(0), None):
                window.add(msg.t_sent - msg.t_sample)
                if link_failed(msg.rl_event):
                    device = policy.device or selector.select(time.monotonic() - t0)
                    if device is not None:
                        failed_at[device] = time.monotonic()  # unhealthy until a ping answers after this
                    if policy.state == "offloaded":
                        # the DMA is already local: make the policy agree now (it resumes once pings answer)
                        policy.update(last_forecast, None, False)
                        epoch += 1
                        decision = transition_decision(policy, epoch, last_forecast, None, time.monotonic())
                        next_pub = time.monotonic()
            now = time.monotonic()
            if now >= next_cpu:
                pi_load = stack.pi_load()
                if load_push is not None:
                    load_push.send(CpuLoad(load=pi_load, t=now))
                next_cpu = now + rm.cpu_period_s
            if now >= next_ping:
                for name in pinger.links:
                    latency = pinger.ping(name)
                    selector.record_ping(name, latency, time.monotonic() - t0)
                    if latency is not None:
                        last_ok[name] = time.monotonic()
                rows = selector.table()
                if len(rows) != last_rows:
                    last_rows = len(rows)
                    ctx.log.info("fog selection: %s", format_table(rows[-1:]))
                next_ping = now + rm.fog_ping_period_s
            now = time.monotonic()
            if now >= next_sample:
                temp = thermometer.read_celsius() if thermometer is not None else None
                cpu = pi_load * 100.0 if sim else read_cpu_percent()
                if temp is not None:
                    t_thermal = (now - t0) * time_scale
                    sample = ResourceSample(t_thermal, cpu, temp, policy.state == "offloaded")
                    history = [*history, sample][-forecaster.history_len :]
                    if samples_log is not None:
                        samples_log.append(sample)
                    forecast = last_forecast = forecaster.predict(history)
                    selected = selector.select(now - t0)
                    in_use = policy.device if policy.state == "offloaded" else selected
                    state = policy.update(forecast, selected, healthy(in_use))
                    tr = policy.last_transition
                    ctx.log.info(
                        "T %.2f °C, CPU %.0f %%, forecast %.2f °C, fog %s, %s",
                        temp,
                        cpu,
                        forecast,
                        selected or "-",
                        state,
                    )
                    if tr is not None:
                        epoch += 1
                        decision = transition_decision(policy, epoch, forecast, temp, now)
                        next_pub = now
                next_sample = now + period
            if now >= next_pub:
                offload_pub.send(msgspec.structs.replace(decision, t=now))
                next_pub = now + rm.offload_republish_s
            if now >= next_vmax:
                t_r = window.estimate_s()
                cap = window.duty_cap(rm.safe_distance_m, cfg.actuation.throttle_curve)
                v_max = window.v_max_mps(rm.safe_distance_m)
                if t_r is not None and cap is not None and v_max is not None:  # all three, from one estimate
                    vmax_pub.send(Vmax(speed_pwm_max=cap, v_max_mps=v_max, pipeline_time_s=t_r))
                next_vmax = now + rm.vmax_period_s
            ctx.heartbeat(now)
            traces.socket.poll(POLL_MS)
    finally:
        pinger.close()
        if samples_log is not None:
            samples_log.close()
