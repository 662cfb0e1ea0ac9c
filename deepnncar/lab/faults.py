"""Fault injection against the real multi-process stack on the simulated HAL (tests/test_faults.py,
scripts/fault_table.py).

`StackUnderTest` starts `deepnncar up` with its runtime directory under a private temp dir, listens to what the GPIO
actor applied (`gpio.actuation`) and to the DMA's traces (`dma.trace`) from a thread, and kills (SIGKILL) or hangs
(SIGSTOP/SIGCONT) one actor at a time. Each fault gives a `FaultResult`: time to neutral throttle, restart time
(from the supervisor's report events), time until the actor is back in the cycle, and whether the simplex rule for
that actor held while it was gone. All times are CLOCK_MONOTONIC, which every process on the machine shares.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import psutil

from deepnncar.actuation import ActuationParams
from deepnncar.config import Config
from deepnncar.messages import Trace, fields_of
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.runtime_dir import resolved_config_path
from deepnncar.runtime.process_config import names_where
from deepnncar.runtime.process_start import actor_name

CHAOS_SITE = Path(__file__).with_name("chaos_site")
NEUTRAL_WITHIN_S = 0.25  # the bound (docs/reliability.md): throttle neutral this long after losing the command path
# The GPIO watchdog (actuation.watchdog_s, 0.20 s) counts from the last command, which may leave just before the
# fault, and the GPIO loop needs a few ms to wake on a loaded machine: a fault "survives" within the bound plus this
# slack, and the table counts the faults over the strict bound separately.
NEUTRAL_SLACK_S = 0.05
RESTART_WITHIN_S = 2.0
NEUTRAL_ON_LOSS = names_where(lambda a: a.neutral_on_loss)  # without one of these the throttle must go neutral
CONTROLLERS = names_where(lambda a: a.controller)  # actors that show up in a trace's `missed` list
# the cycle keeps running without these (and their loss is not in `missed`): a fault must show such cycles
CYCLE_RUNS_WITHOUT = frozenset({"opto", "gpio"})


def source_without_lec(trace: Trace) -> str:
    """Who must drive a cycle the LEC missed (simplex, Sec. III): the safe controller alone, which itself stops when
    it sees no lane (its STOP)."""
    return "stop" if trace.lane_count == 0 else "cv"


@dataclass
class FaultResult:
    kind: str  # "kill" | "stop" | "chaos"
    actor: str
    t_fault: float
    neutral_s: float | None = None  # fault -> first neutral actuation (None: none seen / not expected)
    restart_s: float | None = None  # fault -> supervisor spawned the replacement
    rejoin_s: float | None = None  # fault -> the actor is back in the cycle
    # GPIO's watchdog's view: the longest time between two commands it applied (stops included), from its last one
    # before the fault to the first one at or after the actor was back (None: no command before the fault)
    command_gap_s: float | None = None
    rule_ok: bool = True  # the simplex rule for this actor held while it was gone, on cycles that really ran
    restarted: bool = False
    cycles_without: int | None = None  # cycles that ran while it was gone (controllers: with it in `missed`)
    notes: str = ""

    @property
    def survived(self) -> bool:
        if not self.rule_ok or self.rejoin_s is None:
            return False
        if self.actor in NEUTRAL_ON_LOSS and not self.neutral_in_time(NEUTRAL_WITHIN_S + NEUTRAL_SLACK_S):
            return False
        if self.kind == "kill":
            return self.restart_s is not None and self.restart_s <= RESTART_WITHIN_S
        if self.kind == "stop":
            return not self.restarted  # a short hang is absorbed by the deadlines, not by a restart
        return True

    def neutral_in_time(self, bound_s: float) -> bool:
        """The throttle was neutral within bound_s of the fault, or no neutral was due: the commands never stopped
        for longer than bound_s, so GPIO's watchdog (watchdog_s after the last command it got, plus its wake-up)
        need not have lapsed. Judged by GPIO's own stamps, not by when the actor was back: its watchdog counts from
        the last command before the fault, which may be up to a period before it."""
        if self.neutral_s is not None:
            return self.neutral_s <= bound_s
        return self.command_gap_s is not None and self.command_gap_s <= bound_s

    def row(self) -> dict[str, Any]:
        return {**asdict(self), "survived": self.survived}


@dataclass
class Observed:
    t: float  # when the observer received it
    msg: Any  # an Actuation or a Trace (deepnncar.messages), read by attribute

    @property
    def type(self) -> str:
        return str(self.msg.type)


FED = frozenset({"command", "stop"})  # the actuations that feed GPIO's watchdog (actors/gpio.py)


def command_gap(acts: list[Observed], t_fault: float, t_back: float) -> tuple[float | None, float]:
    """The longest time between two commands GPIO applied (stops included) from its last one before t_fault to the
    first one observed at or after t_back (the actor back); None if none came before the fault. With the window's
    end: the time of its last applied command (t_back if none came)."""
    fed = [m for m in acts if m.msg.reason in FED]
    before = [m.msg.t_applied for m in fed if m.msg.t_applied < t_fault]
    end = next((m for m in fed if m.t >= t_back), None)
    t_end = t_back if end is None else end.msg.t_applied
    if not before:
        return None, t_end
    stamps = [before[-1], *(m.msg.t_applied for m in fed if t_fault <= m.msg.t_applied <= t_end)]
    if end is None:
        stamps.append(t_back)  # no command yet: the gap lasts at least until the actor was back
    return max((b - a for a, b in itertools.pairwise(stamps)), default=0.0), t_end


@dataclass
class Observer:
    """Collects gpio.actuation and dma.trace in a thread (a Bus belongs to the thread that made it)."""

    runtime_dir: Path
    messages: list[Observed] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    ready: threading.Event = field(default_factory=threading.Event)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="fault-observer", daemon=True)
        self._thread.start()
        self.ready.wait(10)

    def _run(self) -> None:
        with Bus(self.runtime_dir, "fault-observer") as bus:
            socks = [bus.subscriber("gpio.actuation", hwm=10000), bus.subscriber("dma.trace", hwm=10000)]
            self.ready.set()
            while not self._stop.is_set():
                for sock in bus.poll(socks, 20):
                    while (msg := sock.recv(0)) is not None:
                        self.messages.append(Observed(time.monotonic(), msg))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)

    def since(self, t: float, msg_type: str) -> list[Observed]:
        return [m for m in list(self.messages) if m.type == msg_type and m.t >= t]


def _children_by_actor(root: psutil.Process) -> dict[str, int]:
    out: dict[str, int] = {}
    with contextlib.suppress(psutil.NoSuchProcess):
        for child in root.children(recursive=True):
            with contextlib.suppress(psutil.NoSuchProcess, psutil.AccessDenied):
                name = actor_name(child)  # forked by the zygote or spawned (deepnncar/runtime/process_start.py)
                if name is not None and child.status() != psutil.STATUS_ZOMBIE:
                    out[name] = child.pid
    return out


class StackUnderTest:
    """One `deepnncar up` run in `workdir` (its runtime dir, log and report live there)."""

    def __init__(
        self,
        workdir: Path,
        strategy: str = "dw",
        duration_s: float = 60.0,
        chaos: str | None = None,
        extra_args: tuple[str, ...] = (),
        hal: str = "sim",
        extra_env: dict[str, str] | None = None,
        new_session: bool = False,
    ) -> None:
        self.workdir = Path(workdir)
        self.hal = hal
        self.extra_env = dict(extra_env or {})
        self.new_session = new_session  # its own process group, so the whole stack can be killed at once
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.strategy = strategy
        self.duration_s = duration_s
        self.chaos = chaos
        self.extra_args = extra_args
        self.report_path = self.workdir / "report.json"
        self.log_path = self.workdir / "actors.log"
        self.chaos_log = self.workdir / "chaos.log"
        # ipc paths must stay short (runtime_dir.MAX_RUNTIME_DIR_LEN): the runtime dir's base is a fresh temp dir
        self.base = Path(tempfile.mkdtemp(prefix="dnc-faults-"))
        self.popen: subprocess.Popen[str] | None = None
        self.observer: Observer | None = None
        self.runtime_dir: Path | None = None
        self.limits = ActuationParams()  # the run's own, once it has started
        self.seen_pids: set[int] = set()
        self.report: dict[str, Any] = {}
        self.stdout = ""
        self.stderr = ""

    # --- lifecycle -------------------------------------------------------------------------------------------
    def env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if k not in ("XDG_RUNTIME_DIR", "DEEPNNCAR_CHAOS")}
        env.update(self.extra_env)
        env["TMPDIR"] = str(self.base)  # the supervisor makes its runtime dir here, so we can find it
        if self.chaos:
            env["DEEPNNCAR_CHAOS"] = self.chaos
            env["DEEPNNCAR_CHAOS_LOG"] = str(self.chaos_log)
            env["PYTHONPATH"] = os.pathsep.join([str(CHAOS_SITE), *filter(None, [env.get("PYTHONPATH")])])
        return env

    def start(self, timeout_s: float = 60.0) -> None:
        cmd = [
            sys.executable, "-m", "deepnncar.cli", "up", "--mode", "autonomous", "--hal", self.hal, "--quiet",
            "--strategy", self.strategy, "--duration", str(self.duration_s),
            "--report", str(self.report_path), "--log", str(self.log_path), *self.extra_args,
        ]  # fmt: skip
        self.popen = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.env(),
            start_new_session=self.new_session,
        )  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while self.runtime_dir is None:
            found = [p for p in self.base.glob("deepnncar-*") if (p / "config.json").exists()]
            if found:
                self.runtime_dir = found[0]
            elif self.popen.poll() is not None:
                raise RuntimeError(f"deepnncar up exited: {self.popen.communicate()[1][-2000:]}")
            elif time.monotonic() > deadline:
                raise RuntimeError(f"stack did not start: {self._tail()}")
            time.sleep(0.05)
        self.limits = Config.model_validate_json(resolved_config_path(self.runtime_dir).read_text()).actuation
        self.observer = Observer(self.runtime_dir)
        self.observer.start()
        self.wait_steady(timeout_s=timeout_s)

    def finish(self, timeout_s: float = 120.0, early: bool = False) -> dict[str, Any]:
        """Wait for the run's end (or end it now with SIGTERM, the orderly stop) and read its report."""
        assert self.popen is not None
        self.pids()
        if early and self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        self.stdout, self.stderr = self.popen.communicate(timeout=timeout_s)
        if self.observer is not None:
            self.observer.close()
        if self.report_path.exists():
            self.report = json.loads(self.report_path.read_text())
        return self.report

    def abort(self) -> None:
        """Stop a run that a failing test left behind: SIGTERM, then SIGKILL, and close the observer."""
        if self.popen is not None and self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.communicate()
        for pid in self.seen_pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)  # a stopped actor cannot handle SIGTERM/pdeathsig
        if self.popen is not None and self.popen.returncode is not None:
            for pid in self.leftovers():  # the supervisor was killed: its actors are orphans now
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        if self.observer is not None:
            self.observer.close()
        shutil.rmtree(self.base, ignore_errors=True)

    def runtime_dir_left(self) -> bool:
        return bool(list(self.base.glob("deepnncar-*")))

    def leftovers(self) -> list[int]:
        """Actor pids seen during the run that still exist (zombies excepted), after finish()."""
        alive = []
        for pid in self.seen_pids:
            with contextlib.suppress(psutil.NoSuchProcess):
                if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                    alive.append(pid)
        return alive

    def _tail(self) -> str:
        return self.log_path.read_text()[-2000:] if self.log_path.exists() else ""

    # --- observation -----------------------------------------------------------------------------------------
    def pids(self) -> dict[str, int]:
        assert self.popen is not None
        try:
            found = _children_by_actor(psutil.Process(self.popen.pid))
        except psutil.NoSuchProcess:  # the run has ended (and been reaped)
            return {}
        self.seen_pids.update(found.values())
        return found

    @property
    def messages(self) -> list[Observed]:
        return list(self.observer.messages) if self.observer is not None else []

    def wait_steady(self, timeout_s: float = 30.0, need: int = 5) -> bool:
        """Until `need` consecutive traces with nothing missed and a driving source (blend/cv/lec) arrive."""
        assert self.observer is not None
        deadline = time.monotonic() + timeout_s
        t0 = time.monotonic()
        while time.monotonic() < deadline:
            traces = self.observer.since(t0, "trace")[-need:]
            if len(traces) == need and all(not m.msg.missed and m.msg.source != "stop" for m in traces):
                self.pids()
                return True
            time.sleep(0.05)
        return False

    # --- faults ----------------------------------------------------------------------------------------------
    def kill(self, actor: str, rejoin_timeout_s: float = 20.0) -> FaultResult:
        pid = self.pids()[actor]
        t_fault = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        result = FaultResult("kill", actor, t_fault)
        new_pid = self._wait_new_pid(actor, pid, rejoin_timeout_s)
        result.restarted = new_pid is not None
        t_new = time.monotonic()  # the replacement exists: what the cycle does from now on is its doing
        rejoined = self._wait_rejoin(actor, t_new, rejoin_timeout_s)
        result.rejoin_s = None if rejoined is None else rejoined - t_fault
        self._judge(result, t_fault, rejoined if rejoined is not None else time.monotonic())
        return result

    def hang(self, actor: str, hold_s: float = 1.0, rejoin_timeout_s: float = 15.0) -> FaultResult:
        pid = self.pids()[actor]
        t_fault = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(hold_s)
        finally:
            os.kill(pid, signal.SIGCONT)
        t_cont = time.monotonic()
        result = FaultResult("stop", actor, t_fault, notes=f"SIGSTOP {hold_s:.1f} s")
        rejoined = self._wait_rejoin(actor, t_cont, rejoin_timeout_s)
        result.rejoin_s = None if rejoined is None else rejoined - t_fault
        result.restarted = self.pids().get(actor) != pid
        self._judge(result, t_fault, t_cont)
        return result

    def _wait_new_pid(self, actor: str, old: int, timeout_s: float) -> int | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pid = self.pids().get(actor)
            if pid is not None and pid != old:
                return pid
            time.sleep(0.02)
        return None

    def _wait_rejoin(self, actor: str, t_from: float, timeout_s: float) -> float | None:
        """When the actor is back in the cycle: a controller's reply is in the trace again; any other actor: the
        car gets a driving command again (traces/actuations after t_from)."""
        assert self.observer is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if actor in CONTROLLERS:
                for m in self.observer.since(t_from, "trace"):
                    if actor not in m.msg.missed and m.msg.source != "stop":
                        return m.t
            else:
                for m in self.observer.since(t_from, "actuation"):
                    if m.msg.reason == "command" and m.msg.t_applied >= t_from:
                        return m.t
            time.sleep(0.02)
        return None

    def _judge(self, result: FaultResult, t_fault: float, t_back: float) -> None:
        """Time to neutral, and the simplex rule while the actor was gone: traces ticked after the kill, so asked of
        a dead actor (only those that list it missed are judged; a zygote restart can be back within 0.2 s)."""
        acts = self.observer.since(0.0, "actuation") if self.observer else []
        before = [m for m in acts if m.msg.t_applied < t_fault]
        result.command_gap_s, t_end = command_gap(acts, t_fault, t_back)
        # a neutral after the commands came back (a later STOP, the next fault) is not this fault's
        neutral = [m for m in acts if m.msg.neutral and t_fault <= m.msg.t_applied <= t_end]
        if before and before[-1].msg.neutral:
            result.neutral_s = 0.0  # already neutral at the fault (e.g. the lane detector's STOP): GPIO stays there
        elif neutral:
            result.neutral_s = neutral[0].msg.t_applied - t_fault
        during = [
            m for m in self.messages
            if m.type == "trace" and t_fault < m.msg.t_tick and m.msg.t_sent < t_back - 0.05
        ]  # fmt: skip
        if result.actor in CYCLE_RUNS_WITHOUT:  # the cycle goes on without it: prove that it did
            ran = [
                m for m in self.messages
                if m.type == "trace" and t_fault < m.msg.t_tick and m.msg.t_sent < t_back
            ]  # fmt: skip
            result.cycles_without = len(ran)
            result.rule_ok = bool(ran)
            result.notes += f"; {len(ran)} cycles ran without {result.actor}"
        if result.actor not in CONTROLLERS:
            return
        gone = [m for m in during if result.actor in m.msg.missed]
        result.cycles_without = len(gone)
        if not gone:  # a check that saw no cycle without the actor has checked nothing
            result.rule_ok = False
            result.notes += "; no cycle saw it missing"
            return
        if result.actor == "lec":
            result.rule_ok = all(m.msg.source == source_without_lec(m.msg) for m in gone)
        elif result.actor == "cv":
            result.rule_ok = all(m.msg.source == "stop" for m in gone)  # no safe controller: stop
        elif result.actor == "rl":
            # hold the weights of the last RL reply the DMA used: an answer in flight at the kill counts, so the
            # reference is the last cycle with a reply before the first cycle without one, not the last before the kill
            first_gone = gone[0].msg.t_tick
            replied = [
                m for m in self.messages
                if m.type == "trace" and m.msg.t_tick < first_gone and m.msg.t_rl is not None
            ]  # fmt: skip
            if not replied:
                result.rule_ok = False
                result.notes += "; no RL reply before it went: nothing to hold"
            else:
                last = replied[-1].msg
                result.rule_ok = all(
                    (m.msg.w_lec, m.msg.w_cv) == (last.w_lec, last.w_cv) or m.msg.source != "blend" for m in gone
                )
        result.notes += f"; {len(gone)} cycles without {result.actor}"

    # --- whole-run checks ------------------------------------------------------------------------------------
    def out_of_range_pwm(self) -> list[dict[str, Any]]:
        bad = []
        for m in self.messages:
            if m.type != "actuation":
                continue
            if not self.limits.in_range(m.msg.steering_duty, m.msg.throttle_duty):
                bad.append(fields_of(m.msg))
        return bad

    def restart_times(self, results: list[FaultResult]) -> None:
        """Fill restart_s from the supervisor's report events (after finish())."""
        restarts = [e for e in self.report.get("events", []) if e["event"] == "restart"]
        for r in results:
            later = [e["t"] for e in restarts if e["actor"] == r.actor and e["t"] >= r.t_fault]
            if later:
                r.restart_s = min(later) - r.t_fault

    def unexplained_restarts(self, results: list[FaultResult]) -> int:
        """Restart events of the report not caused by one of our kills."""
        explained: Counter[str] = Counter(r.actor for r in results if r.kind == "kill")
        got: Counter[str] = Counter(e["actor"] for e in self.report.get("events", []) if e["event"] == "restart")
        return sum(max(0, n - explained[a]) for a, n in got.items())

    def chaos_counts(self) -> dict[str, dict[str, int]]:
        """Injected drops and delays per endpoint, from the chaos log."""
        out: dict[str, dict[str, int]] = {}
        if not self.chaos_log.exists():
            return out
        for line in self.chaos_log.read_text().splitlines():
            parts = line.split()
            if len(parts) == 4:
                per = out.setdefault(parts[1], {"drop": 0, "delay": 0})
                per[parts[2]] = per.get(parts[2], 0) + 1
        return out


def kill_schedule(actors: list[str], repeats: int, seed: int) -> list[tuple[str, float]]:
    """Each actor `repeats` times, in a seeded shuffled order, each with a random extra wait (0-0.5 s) before the
    kill so it lands at a random moment of the cycle."""
    rng = np.random.default_rng(seed)
    order = [a for a in actors for _ in range(repeats)]
    rng.shuffle(order)
    return [(a, float(rng.uniform(0.0, 0.5))) for a in order]


def table(results: list[FaultResult]) -> list[dict[str, Any]]:
    """Per fault kind and actor: injected, survived, worst time to neutral, worst restart, worst rejoin (ms)."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for r in results:
        row = rows.setdefault(
            (r.kind, r.actor),
            {"fault": r.kind, "actor": r.actor, "injected": 0, "survived": 0,
             "worst_neutral_ms": None, "neutral_over_250ms": 0, "worst_restart_ms": None, "worst_rejoin_ms": None},
        )  # fmt: skip
        row["injected"] += 1
        row["survived"] += int(r.survived)
        over = r.actor in NEUTRAL_ON_LOSS and not r.neutral_in_time(NEUTRAL_WITHIN_S)
        row["neutral_over_250ms"] += int(over)
        for key, value in (("worst_neutral_ms", r.neutral_s), ("worst_restart_ms", r.restart_s),
                           ("worst_rejoin_ms", r.rejoin_s)):  # fmt: skip
            if value is not None and (r.actor in NEUTRAL_ON_LOSS or key != "worst_neutral_ms"):
                row[key] = max(row[key] or 0.0, value * 1000.0)
    return list(rows.values())


def markdown(rows: list[dict[str, Any]]) -> str:
    def cell(v: Any) -> str:
        return "-" if v is None else (f"{v:.0f}" if isinstance(v, float) else str(v))

    head = (
        "| fault | actor | injected | survived | worst time to neutral, ms | neutral > 250 ms | worst restart, ms "
        "| worst rejoin, ms |"
    )
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['fault']} | {r['actor']} | {r['injected']} | {r['survived']} | {cell(r['worst_neutral_ms'])} | "
            f"{r['neutral_over_250ms'] if r['actor'] in NEUTRAL_ON_LOSS else '-'} | "
            f"{cell(r['worst_restart_ms'])} | {cell(r['worst_rejoin_ms'])} |"
        )
    return "\n".join(lines)


# --- the fail-safe inside pigpiod: the car HAL against a pigpiod (tests/pigpio_standin.py) -----------------------

FAILSAFE_FAULTS = ("kill_gpio", "stop_gpio", "kill_supervisor", "kill_group")
FAILSAFE_VIDEO_S = 90.0


class PwmChangeLike(Protocol):
    t: float
    gpio: int
    duty: int
    source: str  # "script N" when the daemon's script set it, else the client connection


@dataclass
class FailsafeResult:
    fault: str  # one of FAILSAFE_FAULTS
    t_fault: float
    neutral_s: float | None = None  # fault -> first neutral throttle applied in the daemon (any source)
    neutral_by: str = ""  # "script" (the fail-safe in pigpiod) or "client" (the GPIO actor or the supervisor)
    script_neutral_s: float | None = None  # fault -> the script's own neutral (None: it did not need to trip)
    driving_again_s: float | None = None  # fault -> a driving throttle again (gpio faults: the stack goes on)
    notes: str = ""

    @property
    def survived(self) -> bool:
        neutral_ok = self.neutral_s is not None and self.neutral_s <= NEUTRAL_WITHIN_S
        goes_on = self.fault in ("kill_gpio", "stop_gpio")
        return neutral_ok and (self.driving_again_s is not None or not goes_on)

    def row(self) -> dict[str, Any]:
        return {**asdict(self), "survived": self.survived}


def write_track_video(path: Path, seconds: float = FAILSAFE_VIDEO_S, fps: float = 30.0) -> Path:
    """A video file for the car HAL's camera: the simulated webcam view at the start of the track, held still,
    so the OpenCV controller steers and the DMA drives (a non-neutral throttle) for the whole file."""
    import cv2

    from deepnncar.config import load_config, resolve_track
    from deepnncar.sim.track import load_track
    from deepnncar.sim.world import World

    cfg = load_config(None)
    frame = World(load_track(resolve_track(cfg.run.track)), cfg.sim, seed=0).render()
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (frame.shape[1], frame.shape[0]))
    writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 60)
    try:
        for _ in range(round(seconds * fps)):
            writer.write(frame)
    finally:
        writer.release()
    return path


class FailsafeProbe:
    """One `deepnncar up --hal car` run against a pigpiod whose PWM log we read (`pwm_changes(since)`)."""

    def __init__(
        self,
        stack: StackUnderTest,
        pwm_changes: Callable[[float], Sequence[PwmChangeLike]],
        throttle_pin: int = 18,
        neutral_hpwm: int = 150_000,
    ) -> None:
        self.stack = stack
        self.pwm_changes = pwm_changes
        self.pin = throttle_pin
        self.neutral = neutral_hpwm

    def throttle(self, since: float = 0.0) -> list[PwmChangeLike]:
        return [c for c in self.pwm_changes(since) if c.gpio == self.pin]

    def driving(self) -> bool:
        last = self.throttle()[-1:]
        return bool(last) and last[0].duty > self.neutral

    def wait_driving(self, since: float, timeout_s: float = 30.0) -> float | None:
        """When a driving throttle (from a client) was applied after `since`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for c in self.throttle(since):
                if c.duty > self.neutral and not c.source.startswith("script"):
                    return c.t
            time.sleep(0.02)
        return None

    def inject(self, fault: str, hold_s: float = 1.0, watch_s: float = 1.0) -> FailsafeResult:
        assert self.stack.popen is not None
        if not self.driving():
            raise RuntimeError(f"{fault}: the car is not driving before the fault")
        pid = self.stack.pids().get("gpio")
        if pid is None:
            raise RuntimeError(f"{fault}: no GPIO actor before the fault")
        t_fault = time.monotonic()
        if fault == "kill_gpio":
            os.kill(pid, signal.SIGKILL)
        elif fault == "stop_gpio":
            os.kill(pid, signal.SIGSTOP)
        elif fault == "kill_supervisor":
            self.stack.popen.kill()
        elif fault == "kill_group":
            os.killpg(self.stack.popen.pid, signal.SIGKILL)
        else:
            raise ValueError(fault)
        result = FailsafeResult(fault, t_fault)
        time.sleep(hold_s if fault == "stop_gpio" else watch_s)
        if fault == "stop_gpio":
            os.kill(pid, signal.SIGCONT)
        neutral = [c for c in self.throttle(t_fault) if c.duty == self.neutral]
        if neutral:
            result.neutral_s = neutral[0].t - t_fault
            result.neutral_by = "script" if neutral[0].source.startswith("script") else "client"
        by_script = [c for c in neutral if c.source.startswith("script")]
        result.script_neutral_s = by_script[0].t - t_fault if by_script else None
        result.notes = ", ".join(f"{c.duty} by {c.source} at +{(c.t - t_fault) * 1000:.0f} ms" for c in neutral[:4])
        if fault in ("kill_gpio", "stop_gpio"):
            again = self.wait_driving(neutral[0].t if neutral else t_fault)
            result.driving_again_s = None if again is None else again - t_fault
        return result
