"""The supervisor behind `deepnncar up`: starts the run's actors, watches their heartbeats, restarts a crashed or
silent actor with backoff, shows a live status line, and shuts down in order (throttle neutral first).

An actor that exits with the user-error status (2: pigpiod down, no camera, a bad file) is not restarted, since a
restart cannot fix it: the supervisor prints the actor's error line, stops the run and reports the failure, and
`up` exits 2. Any other crash prints the actor's last line once and restarts it with backoff."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from deepnncar.atomic import atomic_write
from deepnncar.config import Config
from deepnncar.errors import EXIT_USER_ERROR
from deepnncar.messages import Heartbeat, SupervisorStatus, fields_of
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.frames import FrameReader
from deepnncar.messaging.runtime_dir import (
    create_runtime_dir,
    remove_runtime_dir,
    resolved_config_path,
    sweep_stale_runtime_dirs,
)
from deepnncar.run_log import RunRecorder
from deepnncar.runtime.actor_output import LogSink, OutputTap
from deepnncar.runtime.process_config import ActorSpec, actors_for, shutdown_order
from deepnncar.runtime.process_start import ActorHandle, ProcessStarter, open_starter
from deepnncar.runtime.run_stats import RunStats

if TYPE_CHECKING:
    from deepnncar.hal.interfaces import Thermometer

TERM_GRACE_S = 2.0
RECORD_SAMPLES_HWM = 64  # about 2 s of labelled samples at 30 Hz (15 MB at most), for --record
STALL_S = 0.5  # a gap this long between two turns of the supervisor's loop (runtime.supervisor_wake_s) is a stall


@dataclass
class ActorProcess:
    spec: ActorSpec
    popen: ActorHandle | None = None
    restarts: int = 0
    started_at: float = 0.0
    last_beat: float | None = None
    restart_at: float | None = None
    backoff_s: float = 0.0
    pids: list[int] = field(default_factory=list)
    tap: OutputTap | None = None  # the running process's output
    first_started_t: float | None = None  # start-up phases: its first process started, its first heartbeat sent
    first_ready_t: float | None = None


@dataclass(frozen=True)
class ActorFailure:
    """Why a run stopped early: an actor's user error (exit status 2)."""

    actor: str
    code: int
    line: str


def why_it_ended(code: int, last_line: str, silent_s: float | None) -> str:
    """What the terminal is told about an actor that ended during the run (not a user error)."""
    if silent_s is not None:
        return f"sent no heartbeat for {silent_s:g} s: killed"
    if code < 0:  # a signal from outside: the process had no last words of its own
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}: {last_line or '(no output)'}"


class Supervisor:
    def __init__(
        self,
        cfg: Config,
        log_file: IO[bytes],
        status_out: IO[str] | None = sys.stderr,
        recorder: RunRecorder | None = None,
        *,
        log_path: Path | None = None,
        errors_out: IO[str] | None = sys.stderr,
        starter: ProcessStarter | None = None,
        startup_marks: dict[str, float] | None = None,
    ) -> None:
        if recorder is not None:  # each sample's frame is read from the camera's ring up to a batch later
            cfg.runtime.frame_slots = max(cfg.runtime.frame_slots, RECORD_SAMPLES_HWM)
        self.cfg = cfg
        self.recorder = recorder
        self._frames: FrameReader | None = None  # the samples' frames, for the recorder
        self.log = LogSink(log_file, log_path)
        self.status_out = status_out
        self.errors_out = errors_out  # actors' errors, even with the status line off
        self.runtime_dir: Path | None = None
        self.actors: dict[str, ActorProcess] = {}
        self.stats = RunStats(hal=cfg.hal)
        self.stop_requested = False
        self.failure: ActorFailure | None = None
        self.events: list[dict[str, Any]] = []
        self._told: set[tuple[str, str]] = set()  # (actor, line) already printed on the terminal
        self._bus: Bus | None = None
        self._last_watch: float | None = None
        self._starter: ProcessStarter | None = starter  # given: already launched by `up` (open_starter)
        self._marks = dict(startup_marks or {})  # `up`'s own start-up timestamps, for the report's phases

    # --- processes -------------------------------------------------------------------------------------------
    def _spawn(self, proc: ActorProcess, now: float) -> int:
        """Start the actor's process; its pid."""
        assert self.runtime_dir is not None and self._starter is not None
        proc.popen = self._starter.start(proc.spec.name, self.runtime_dir)  # forked by the zygote, or spawned
        assert proc.popen.stdout is not None
        proc.tap = OutputTap(proc.spec.name, proc.popen.stdout, self.log)
        proc.started_at = now
        if proc.first_started_t is None:
            proc.first_started_t = time.monotonic()
        proc.last_beat = None
        proc.restart_at = None
        proc.pids.append(proc.popen.pid)
        return proc.popen.pid

    def _watch(self, now: float) -> None:
        rt = self.cfg.runtime
        self._forgive_own_stall(now)
        for proc in self.actors.values():
            if proc.popen is None:
                if proc.restart_at is not None and now >= proc.restart_at:
                    proc.restarts += 1
                    pid = self._spawn(proc, now)
                    self.events.append({"t": now, "event": "restart", "actor": proc.spec.name, "pid": pid})
                continue
            code = proc.popen.poll()
            silent_since = proc.last_beat if proc.last_beat is not None else proc.started_at
            limit = rt.heartbeat_timeout_s if proc.last_beat is not None else rt.startup_timeout_s
            hung = code is None and now - silent_since > limit
            if hung:
                proc.popen.kill()  # hung: a heartbeat-less actor is as good as dead
                proc.popen.wait()
                code = -signal.SIGKILL
                self.events.append({"t": now, "event": "hung", "actor": proc.spec.name})
            if code is not None:
                if proc.spec.name == "gpio":
                    self._neutral_after_gpio_exit()
                exit_event = {"t": now, "event": "exit", "actor": proc.spec.name, "code": code}
                if hung:
                    exit_event["silent_s"] = limit
                self.events.append(exit_event)
                proc.popen = None
                self._reaped(proc, code, now, exit_event)

    def _reaped(self, proc: ActorProcess, code: int, now: float, exit_event: dict[str, Any]) -> None:
        """An actor's process has ended during the run: stop on a user error, else restart it with backoff."""
        tap, proc.tap = proc.tap, None
        last_line = tap.finish() if tap is not None else ""
        if code == EXIT_USER_ERROR:
            # A restart cannot fix pigpiod being down or a missing camera: stop the run with the actor's line.
            line = (tap.user_error if tap is not None else None) or last_line or f"{proc.spec.name}: exit status 2"
            if self.failure is None:  # two in one watch (gpio and opto without pigpiod): the first is the run's
                self.failure = ActorFailure(proc.spec.name, code, line)
            exit_event["user_error"] = line
            self._say(line)
            return
        self._tell(proc.spec.name, why_it_ended(code, last_line, exit_event.get("silent_s")))
        rt = self.cfg.runtime
        first, cap = rt.restart_backoff_s
        ran_long = now - proc.started_at > 10 * cap  # a long healthy run starts the backoff over
        proc.backoff_s = first if ran_long else min(cap, max(first, 2 * proc.backoff_s))
        proc.restart_at = now + proc.backoff_s
        exit_event["restart_in_s"] = proc.backoff_s

    def _tell(self, actor: str, what: str) -> None:
        """An actor's error on the terminal, once per distinct line; its restarts show in the status line."""
        if (actor, what) in self._told:
            return
        self._told.add((actor, what))
        log = f" (log {self.log.path})" if self.log.path is not None else ""
        self._say(f"deepnncar up: {actor} {what}; restarting{log}")

    def _say(self, line: str) -> None:
        out = self.errors_out
        if out is None:
            return
        clear = "\r\x1b[K" if self.status_out is not None else ""  # over the live status line
        out.write(f"{clear}{line}\n")
        out.flush()

    def _forgive_own_stall(self, now: float) -> None:
        """When this loop itself did not run for a while (the whole machine starved: docs/reliability.md, "Soak"),
        the actors' silence in that time is not theirs: move their heartbeat clocks on by the gap, so a machine-wide
        stall does not read as every actor hung at once."""
        gap = now - self._last_watch if self._last_watch is not None else 0.0
        self._last_watch = now
        self.stats.on_supervisor_gap(now, gap)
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
        for name in shutdown_order(list(self.actors)):
            popen = self.actors[name].popen
            if popen is None or popen.poll() is not None:
                continue
            self.events.append({"t": time.monotonic(), "event": "stop", "actor": name})
            popen.send_signal(signal.SIGTERM)
            try:
                popen.wait(timeout=TERM_GRACE_S)
            except subprocess.TimeoutExpired:
                popen.kill()
                popen.wait()
            self.events.append({"t": time.monotonic(), "event": "stopped", "actor": name, "code": popen.returncode})
        for proc in self.actors.values():
            if proc.tap is not None:
                proc.tap.finish()  # the last lines they wrote on the way out reach the log

    # --- run -------------------------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        # our handlers before the directory exists: a Ctrl-C or SIGTERM in between would leave it behind
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        bus: Bus | None = None
        try:
            for stale in sweep_stale_runtime_dirs():  # what a SIGKILLed run left behind
                self.log.write(f"supervisor: removed the runtime directory of a run that was killed: {stale}\n")
            self.runtime_dir = create_runtime_dir()
            atomic_write(resolved_config_path(self.runtime_dir), self.cfg.model_dump_json(), durable=False)
            bus = Bus(self.runtime_dir, "supervisor", dims=self.cfg.image_dims())
            self._starter = self._open_starter(self._starter)
            return self._loop(bus)
        finally:
            self._shutdown()
            if self._starter is not None:
                self._starter.close()
            if bus is not None:
                bus.close()
            if self.runtime_dir is not None:
                remove_runtime_dir(self.runtime_dir)
            for s, handler in previous.items():
                signal.signal(s, handler)

    def _open_starter(self, starter: ProcessStarter | None) -> ProcessStarter:
        """Where actors come from (docs/architecture.md, "Process start"); the zygote's own output goes to the log."""
        starter = starter or open_starter(self.cfg)
        if starter.output is not None:
            OutputTap("zygote", starter.output, self.log)
        return starter

    def _on_signal(self, _signum: int, _frame: object) -> None:
        self.stop_requested = True

    def _loop(self, bus: Bus) -> dict[str, Any]:
        self._bus = bus
        heartbeats = bus.puller("supervisor.heartbeat")
        feeds = [bus.subscriber("dma.trace"), bus.subscriber("gpio.actuation"), bus.subscriber("opto.speed")]
        if self.cfg.hal == "sim":
            feeds.append(bus.subscriber("world.truth"))
        if self.recorder is not None:
            # every sample is recorded: a queue deep enough for the batches of supervisor_wake_s and a stall
            feeds.append(bus.subscriber("mba.sample", hwm=RECORD_SAMPLES_HWM))
            assert bus.runtime_dir is not None  # the supervisor's bus is the one that owns the run's dir
            self._frames = FrameReader(bus.runtime_dir, bus.dims)
        status = bus.publisher("supervisor.status")  # restarts per actor, for the web dashboard
        thermometer = self._car_thermometer()
        t0 = time.monotonic()
        self.stats.started_at = t0
        for spec in actors_for(self.cfg):
            self.actors[spec.name] = proc = ActorProcess(spec)
            self._spawn(proc, t0)
        run = self.cfg.run
        next_status = t0
        # Feeds come at the cycle rate: taken in batches every supervisor_wake_s, not one wake-up per message
        # (0: wake on each, as before). Heartbeats are watched at the same few Hz (docs/results.md, "CPU").
        wake_s = self.cfg.runtime.supervisor_wake_s
        while not self.stop_requested and self.failure is None:
            now = time.monotonic()
            self._take_in(bus, heartbeats, feeds, now, 0 if wake_s > 0 else 20)
            self._watch(now)
            elapsed = now - t0
            if run.laps is not None and self.stats.laps >= run.laps:
                break
            if run.cycles is not None and self.stats.cycles >= run.cycles:
                break
            if run.duration_s is not None and elapsed >= run.duration_s:
                break
            if now >= next_status:
                restarts = [p.restarts for p in self.actors.values()]
                status.send(SupervisorStatus(actors=list(self.actors), restarts=restarts, t=now))
                if thermometer is not None:
                    self.stats.on_temperature(thermometer.read_celsius())
                if self.status_out is not None:
                    self.status_out.write("\r" + self.stats.status_line(elapsed, self._restarts()) + "\x1b[K")
                    self.status_out.flush()
                next_status = now + self.cfg.runtime.status_period_s
            if wake_s > 0:
                time.sleep(max(0.0, now + wake_s - time.monotonic()))
        self._take_in(bus, heartbeats, feeds, time.monotonic(), 0)  # what came in since the last batch counts too
        if self.status_out is not None:
            self.status_out.write("\n")
        return self.report(time.monotonic() - t0)

    def _take_in(self, bus: Bus, heartbeats: Any, feeds: list[Any], now: float, timeout_ms: int) -> None:
        """Every message waiting on the heartbeat and feed sockets (waiting up to timeout_ms for the first)."""
        for sock in bus.poll([heartbeats, *feeds], timeout_ms):
            while (msg := sock.recv(0)) is not None:
                if sock is heartbeats:
                    assert isinstance(msg, Heartbeat)  # the endpoint's declared message
                    proc = self.actors.get(msg.name)
                    if proc is not None and proc.popen is not None and msg.pid == proc.popen.pid:
                        proc.last_beat = now
                        if proc.first_ready_t is None:  # the actor's first heartbeat: set up and in its loop
                            proc.first_ready_t = msg.t
                        self.stats.on_heartbeat(msg)
                else:
                    self.stats.on_message(msg, now)
                    if self.recorder is not None and msg.type in ("trace", "truth"):
                        self.recorder.add(msg.type, fields_of(msg))
                    elif self.recorder is not None and self._frames is not None and msg.type == "sample":
                        image = self._frames.copy(msg)  # None: the camera lapped the ring first, not recorded
                        if image is not None:
                            self.recorder.add(msg.type, fields_of(msg), image)

    def _car_thermometer(self) -> Thermometer | None:
        """The car's thermometer, read by the supervisor for the status line and the report (None on the simulated
        HAL, whose temperature is the world's ground truth, or when the car has no readable sensor)."""
        if self.cfg.hal != "car":
            return None
        from deepnncar.hal.car.factory import open_thermometer

        log = logging.getLogger("deepnncar.supervisor")
        if not log.handlers:
            handler = logging.StreamHandler(self.log)  # LogSink writes text lines
            handler.setFormatter(logging.Formatter("%(asctime)s supervisor[%(process)d] %(levelname)s %(message)s"))
            log.addHandler(handler)
            log.propagate = False
        thermometer = open_thermometer(self.cfg.car, log)
        self.stats.thermometer = None if thermometer is None else thermometer.source
        return thermometer

    def _restarts(self) -> int:
        return sum(p.restarts for p in self.actors.values())

    def report(self, elapsed_s: float) -> dict[str, Any]:
        report = self.stats.report(elapsed_s)
        report["strategy"] = self.cfg.run.strategy
        report["hal"] = self.cfg.hal
        report["track"] = self.cfg.run.track
        report["log"] = None if self.log.path is None else str(self.log.path)
        report["failure"] = None if self.failure is None else asdict(self.failure)
        report["actors"] = {
            name: {"pid": p.pids[-1] if p.pids else None, "pids": p.pids, "restarts": p.restarts}
            for name, p in self.actors.items()
        }
        report["events"] = self.events
        report["supervisor_pid"] = os.getpid()
        starter = self._starter
        report["process_start"] = {
            "method": self.cfg.runtime.process_start,
            "zygote_pid": starter and starter.pid,
            "zygote_launches": getattr(starter, "launches", []),  # "fork" from `up`, or "exec" (process_start.py)
        }
        report["startup_t"] = self._startup_marks()
        return report

    def _startup_marks(self) -> dict[str, Any]:
        """When each start-up phase ended (CLOCK_MONOTONIC, shared by every process; docs/results.md, "Start-up"):
        `up` launched and checked the run's files, the zygote was ready, each actor was started and sent its first
        heartbeat, the first frame was captured and sampled, the first command applied."""
        import psutil  # (the supervisor already has it loaded: the process start's actor naming)

        wall_to_mono = time.monotonic() - time.time()
        marks: dict[str, Any] = {"process_t": psutil.Process().create_time() + wall_to_mono, **self._marks}
        if self._starter is not None:
            marks.update(self._starter.marks)
        marks["supervisor_t"] = self.stats.started_at
        marks["actor_started_t"] = {n: p.first_started_t for n, p in self.actors.items()}
        marks["actor_ready_t"] = {n: p.first_ready_t for n, p in self.actors.items()}
        marks.update(self.stats.first_cycle_marks())
        return marks
