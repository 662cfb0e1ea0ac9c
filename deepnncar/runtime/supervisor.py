"""The supervisor behind `deepnncar up`: starts the run's actors, watches their heartbeats, restarts a crashed or
silent actor with backoff, shows a live status line, and shuts down in order (throttle neutral first)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from deepnncar.actors.base import resolved_config_path
from deepnncar.config import Config
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir
from deepnncar.runtime.process_config import ActorSpec, actors_for
from deepnncar.runtime.recording import RunRecorder
from deepnncar.runtime.run_stats import RunStats

SHUTDOWN_FIRST = ("dma", "gpio")  # stop deciding, then go neutral, then the rest
TERM_GRACE_S = 2.0
STALL_S = 0.5  # a gap this long between two turns of the supervisor's loop (it polls every 20 ms) is a stall


@dataclass
class ActorProcess:
    spec: ActorSpec
    popen: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    started_at: float = 0.0
    last_beat: float | None = None
    restart_at: float | None = None
    backoff_s: float = 0.0
    pids: list[int] = field(default_factory=list)


class Supervisor:
    def __init__(
        self,
        cfg: Config,
        log_file: IO[bytes],
        status_out: IO[str] | None = sys.stderr,
        recorder: RunRecorder | None = None,
    ) -> None:
        self.cfg = cfg
        self.recorder = recorder
        self.log_file = log_file
        self.status_out = status_out
        self.runtime_dir: Path | None = None
        self.actors: dict[str, ActorProcess] = {}
        self.stats = RunStats()
        self.stop_requested = False
        self.events: list[dict[str, Any]] = []
        self._bus: Bus | None = None
        self._last_watch: float | None = None

    # --- processes -------------------------------------------------------------------------------------------
    def _spawn(self, proc: ActorProcess, now: float) -> None:
        assert self.runtime_dir is not None
        cmd = [sys.executable, "-m", "deepnncar.actors", proc.spec.name, "--runtime-dir", str(self.runtime_dir)]
        proc.popen = subprocess.Popen(cmd, stdout=self.log_file, stderr=self.log_file, stdin=subprocess.DEVNULL)
        proc.started_at = now
        proc.last_beat = None
        proc.restart_at = None
        proc.pids.append(proc.popen.pid)

    def _watch(self, now: float) -> None:
        rt = self.cfg.runtime
        self._forgive_own_stall(now)
        for proc in self.actors.values():
            if proc.popen is None:
                if proc.restart_at is not None and now >= proc.restart_at:
                    proc.restarts += 1
                    self._spawn(proc, now)
                    self.events.append({"t": now, "event": "restart", "actor": proc.spec.name, "pid": proc.popen.pid})
                continue
            code = proc.popen.poll()
            silent_since = proc.last_beat if proc.last_beat is not None else proc.started_at
            limit = rt.heartbeat_timeout_s if proc.last_beat is not None else rt.startup_timeout_s
            if code is None and now - silent_since > limit:
                proc.popen.kill()  # hung: a heartbeat-less actor is as good as dead
                proc.popen.wait()
                code = -signal.SIGKILL
                self.events.append({"t": now, "event": "hung", "actor": proc.spec.name})
            if code is not None:
                if proc.spec.name == "gpio":
                    self._neutral_after_gpio_exit()
                self.events.append({"t": now, "event": "exit", "actor": proc.spec.name, "code": code})
                proc.popen = None
                first, cap = rt.restart_backoff_s
                ran_long = now - proc.started_at > 10 * cap  # a long healthy run starts the backoff over
                proc.backoff_s = first if ran_long else min(cap, max(first, 2 * proc.backoff_s))
                proc.restart_at = now + proc.backoff_s

    def _forgive_own_stall(self, now: float) -> None:
        """When this loop itself did not run for a while (the whole machine starved: docs/reliability.md, "Soak"),
        the actors' silence in that time is not theirs: move their heartbeat clocks on by the gap, so a machine-wide
        stall does not read as every actor hung at once."""
        gap = now - self._last_watch if self._last_watch is not None else 0.0
        self._last_watch = now
        if gap <= STALL_S:
            return
        for proc in self.actors.values():
            if proc.last_beat is not None:
                proc.last_beat += gap
            proc.started_at += gap
        self.events.append({"t": now, "event": "stall", "actor": "supervisor", "gap_s": round(gap, 3)})

    def _neutral_after_gpio_exit(self) -> None:
        """The outputs keep the dead GPIO actor's last duty (pigpiod does): neutral now, not at its replacement's
        start; the fail-safe script in pigpiod is the backstop if this fails (docs/reliability.md)."""
        from deepnncar.hal.factory import set_neutral_once  # lazily: the supervisor stays small

        if self._bus is None:
            return
        try:
            set_neutral_once(self.cfg, self._bus)
        except Exception as err:  # pigpiod down, or anything else: it must not take the supervisor down
            self.events.append({"t": time.monotonic(), "event": "neutral_failed", "actor": "gpio", "error": str(err)})

    def _shutdown(self) -> None:
        ordered = [n for n in SHUTDOWN_FIRST if n in self.actors]
        ordered += [n for n in reversed(list(self.actors)) if n not in ordered]
        for name in ordered:
            popen = self.actors[name].popen
            if popen is None or popen.poll() is not None:
                continue
            popen.send_signal(signal.SIGTERM)
            try:
                popen.wait(timeout=TERM_GRACE_S)
            except subprocess.TimeoutExpired:
                popen.kill()
                popen.wait()
            self.events.append({"t": time.monotonic(), "event": "stopped", "actor": name, "code": popen.returncode})

    # --- run -------------------------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        self.runtime_dir = create_runtime_dir()
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        bus: Bus | None = None
        try:
            resolved_config_path(self.runtime_dir).write_text(self.cfg.model_dump_json())
            bus = Bus(self.runtime_dir, "supervisor")
            return self._loop(bus)
        finally:
            self._shutdown()
            if bus is not None:
                bus.close()
            remove_runtime_dir(self.runtime_dir)
            for s, handler in previous.items():
                signal.signal(s, handler)

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.stop_requested = True

    def _loop(self, bus: Bus) -> dict[str, Any]:
        self._bus = bus
        heartbeats = bus.puller("supervisor.heartbeat")
        feeds = [bus.subscriber("dma.trace"), bus.subscriber("gpio.actuation")]
        if self.cfg.hal == "sim":
            feeds.append(bus.subscriber("world.truth"))
        if self.recorder is not None:
            feeds.append(bus.subscriber("mba.sample"))
        t0 = time.monotonic()
        self.stats.started_at = t0
        for spec in actors_for(self.cfg):
            self.actors[spec.name] = proc = ActorProcess(spec)
            self._spawn(proc, t0)
        run = self.cfg.run
        next_status = t0
        while not self.stop_requested:
            now = time.monotonic()
            for sock in bus.poll([heartbeats, *feeds], 20):
                while (msg := sock.recv(0)) is not None:
                    if sock is heartbeats:
                        proc = self.actors.get(msg.fields["name"])
                        if proc is not None and proc.popen is not None and msg.fields["pid"] == proc.popen.pid:
                            proc.last_beat = now
                            self.stats.on_heartbeat(msg)
                    else:
                        self.stats.on_message(msg, now)
                        if self.recorder is not None and msg.type in ("sample", "trace"):
                            self.recorder.add(msg)
            self._watch(now)
            elapsed = now - t0
            if run.laps is not None and self.stats.laps >= run.laps:
                break
            if run.duration_s is not None and elapsed >= run.duration_s:
                break
            if self.status_out is not None and now >= next_status:
                self.status_out.write("\r" + self.stats.status_line(elapsed, self._restarts()) + "\x1b[K")
                self.status_out.flush()
                next_status = now + self.cfg.runtime.status_period_s
        if self.status_out is not None:
            self.status_out.write("\n")
        return self.report(time.monotonic() - t0)

    def _restarts(self) -> int:
        return sum(p.restarts for p in self.actors.values())

    def report(self, elapsed_s: float) -> dict[str, Any]:
        report = self.stats.report(elapsed_s)
        report["strategy"] = self.cfg.run.strategy
        report["hal"] = self.cfg.hal
        report["track"] = self.cfg.run.track
        report["actors"] = {
            name: {"pid": p.pids[-1] if p.pids else None, "pids": p.pids, "restarts": p.restarts}
            for name, p in self.actors.items()
        }
        report["events"] = self.events
        report["supervisor_pid"] = os.getpid()
        return report
