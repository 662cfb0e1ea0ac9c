"""The car side of the desk-client link, pure logic: modes, e-stop, liveness, what the DMA does (docs/client.md).

Paper 'Operating Modes': data collection (the client drives, the car records), autonomous driving, livestream
tracking (frames to the client). All modes' actors run together; the link actor owns the current mode and tells the
DMA over `link.control`, so a mode switch from the client is one message, not a restart. GPIO stays the only writer
of PWM: in the manual modes the DMA forwards the client's command, in every mode an e-stop or a lost link becomes a
`stop` command, and GPIO's own watchdog (actuation.watchdog_s, 200 ms) covers a dead link actor or DMA.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.actuation import ActuationParams, limit_command
from deepnncar.errors import UserError
from deepnncar.lease import Lease
from deepnncar.messages import ClientCommand, LinkControl

Mode = Literal["autonomous", "data-collection", "livestream"]
MODES: tuple[str, ...] = ("autonomous", "data-collection", "livestream")
MANUAL_MODES = frozenset({"data-collection", "livestream"})  # the client's sticks drive the car
DmaAction = Literal["autonomous", "forward", "stop", "idle"]
LOST_REASONS = frozenset({"link lost", "driver let go"})

SERVER_SECRET = "car.key_secret"  # in link.keys_dir
SERVER_PUBLIC = "car.key"
ALLOWED_CLIENTS = "desk-clients"  # allow-list of desk clients in link.keys_dir (clients/ is the fog's)


class LinkParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(
        False, description="run the link in autonomous mode too (it always runs in data-collection and livestream)"
    )
    bind: str = Field(
        "tcp://0.0.0.0:5570",
        description="where the car listens: commands on port P, telemetry on P+1, frames on P+2 (paper 'Operating "
        "Modes': the client talks to the car over TCP)",
    )
    keys_dir: str = Field(
        "~/.config/deepnncar/keys",
        description=f"holds car.key_secret (made by `deepnncar keys`) and the allow-list {ALLOWED_CLIENTS}/*.key "
        "(docs/client.md)",
    )
    client_timeout_s: float = Field(
        0.12,
        gt=0.0,
        le=0.2,
        description="a client silent this long has lost the link: neutral (3-4 commands at 30 Hz; leaves 130 ms "
        "for link -> DMA -> GPIO on a loaded Pi, the bound of docs/reliability.md is 250 ms)",
    )
    lease_timeout_s: float = Field(
        1.0,
        gt=0.0,
        le=30.0,
        description="one driver at a time: a silent driver keeps the lease this long, so another client can take "
        "it only after (neutral comes much sooner, at client_timeout_s)",
    )
    control_period_s: float = Field(0.05, gt=0.0, le=0.1, description="link.control refresh to the DMA")
    telemetry_hz: float = Field(10.0, gt=0.0, le=60.0, description="telemetry rate to the client")
    stream_hz: float = Field(30.0, gt=0.0, le=60.0, description="camera frames to the client (paper: 30 FPS)")
    jpeg_quality: int = Field(80, ge=10, le=100, description="JPEG quality of streamed frames")
    dataset_dir: str = Field("datasets/drive", description="data-collection records here (docs/dataset.md), appended")


def link_runs(mode: str, params: LinkParams, web_enabled: bool = False) -> bool:
    """The link actor runs in the manual modes always, in autonomous mode when enabled or when the web dashboard
    runs (the web's commands reach the DMA through it)."""
    return mode in MANUAL_MODES or params.enabled or web_enabled


def desk_link_on(params: LinkParams, web_enabled: bool) -> bool:
    """The CurveZMQ desk side opens unless the web dashboard runs and there are no desk keys (web only)."""
    return not web_enabled or key_paths(params.keys_dir)[0].exists()


def link_addresses(bind: str) -> tuple[str, str, str]:
    """(commands, telemetry, frames) addresses from "tcp://HOST:PORT": ports P, P+1, P+2."""
    prefix, sep, port_text = bind.rpartition(":")
    if not bind.startswith("tcp://") or not sep or not port_text.isdigit() or not 0 < int(port_text) < 65534:
        raise UserError(bind, "link address must be tcp://HOST:PORT with a port below 65534")
    port = int(port_text)
    return f"{prefix}:{port}", f"{prefix}:{port + 1}", f"{prefix}:{port + 2}"


def key_paths(keys_dir: str | Path) -> tuple[Path, Path]:
    """(the car's secret key file, the client allow-list folder)."""
    base = Path(keys_dir).expanduser()
    return base / SERVER_SECRET, base / ALLOWED_CLIENTS


@dataclass
class LinkState:
    """What the car believes about the client and the mode. Mutated only by LinkLogic."""

    mode: str
    set_speed_mps: float
    steering_duty: float
    throttle_duty: float
    estop: bool = False
    reason: str = ""
    recording: bool = False
    last_heard: float | None = None  # the driver's last command (or its release)
    ever_connected: bool = False
    lost: bool = False  # a client that was connected went quiet (and has not come back)
    last_seq: int = 0
    applied: dict[int, int] = field(default_factory=dict)  # session -> last request_id applied
    waiting: dict[int, tuple[int, float]] = field(default_factory=dict)  # watcher -> (request_id, first heard)


class LinkLogic:
    """Pure: client commands and the clock in, the state out.

    One driver at a time: the first client (session) to send a command takes the lease and keeps it with every
    command; another client's commands are ignored until the driver sends `release` or is silent for
    `lease_timeout_s`. A driver silent for `client_timeout_s` already means neutral (the lost-link rule); it drives
    again with its next command while it still holds the lease. A watcher's e-stop applies: anyone connected may
    stop the car, only the driver drives. A watcher's other request waits: when the watcher takes the lease, it
    applies if the driver never spoke after it (the driver had quit: a desk client started anew within the lease),
    and is refused, not queued, if the driver did (somebody else was driving when it was pressed).
    """

    def __init__(self, params: LinkParams, actuation: ActuationParams, mode: str, set_speed_mps: float) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}")
        self.params = params
        self.actuation = actuation
        self.state = LinkState(
            mode=mode,
            set_speed_mps=set_speed_mps,
            steering_duty=actuation.neutral_steering_duty,
            throttle_duty=actuation.neutral_throttle_duty,
        )
        self.lease: Lease[int] = Lease(max(params.lease_timeout_s, params.client_timeout_s))

    def alive(self, now: float) -> bool:
        """A driver holds the lease and spoke within client_timeout_s."""
        last = self.state.last_heard
        return self.lease.holder(now) is not None and last is not None and now - last < self.params.client_timeout_s

    def driver(self, now: float) -> int | None:
        """The driving client's session, None when nobody drives."""
        return self.lease.holder(now)

    def on_command(self, cmd: ClientCommand, now: float) -> bool:
        """A client_command arrived (already schema-checked). False: not from the driver, so only an e-stop in it
        counted."""
        s = self.state
        session, request_id, request = cmd.session, cmd.request_id, cmd.request
        if request == "release" and s.applied.get(session) != request_id:
            s.applied[session] = request_id
            if self.lease.release(session, now):
                s.last_heard = now
                self._let_go()
            return False
        if not self.lease.acquire(session, now):
            if request and s.applied.get(session) != request_id:
                if request == "estop":
                    s.applied[session] = request_id
                    self._apply(request)
                elif s.waiting.get(session, (None, 0.0))[0] != request_id:
                    s.waiting[session] = (request_id, now)  # decided when this client takes the lease
            return False
        driver_heard = s.last_heard  # when this command takes the lease over: the previous driver's last word
        s.ever_connected = True
        s.last_heard = now
        s.last_seq = cmd.seq
        if s.lost:
            s.lost = False
            if s.estop and s.reason in LOST_REASONS:
                s.reason = f"{s.reason} (client back: press A, X, Y or Start)"
            elif s.reason in LOST_REASONS:
                s.reason = ""
        act = limit_command(self.actuation, cmd.steering_duty, cmd.throttle_duty)
        s.steering_duty, s.throttle_duty = act.steering_duty, act.throttle_duty
        s.set_speed_mps = cmd.set_speed_mps
        waited = s.waiting.pop(session, None)
        if request and s.applied.get(session) != request_id:
            s.applied[session] = request_id
            driven_after = waited is not None and waited[0] == request_id and (driver_heard or 0.0) > waited[1]
            if not driven_after:  # pressed while another drove: refused, not queued for when the lease frees
                self._apply(request)
        return True

    def _let_go(self) -> None:
        """The driver released the lease: neutral, as for a lost link (latched in autonomous mode)."""
        s = self.state
        s.lost = True
        if s.mode == "autonomous":
            s.estop = True
        if not s.estop or s.mode == "autonomous":
            s.reason = "driver let go"

    def _apply(self, request: str) -> None:
        s = self.state
        if request == "estop":
            s.estop, s.reason, s.recording = True, "client e-stop", False
        elif request == "resume":
            s.estop, s.reason = False, ""
        elif request == "record_toggle":
            if s.mode != "data-collection":
                s.mode, s.recording, s.estop, s.reason = "data-collection", True, False, ""
            else:
                s.recording = not s.recording
        elif request in MODES:
            s.mode, s.estop, s.reason = request, False, ""
            s.recording = s.recording and request == "data-collection"

    def tick(self, now: float) -> None:
        """A client that was connected went quiet: neutral in every mode. In the manual modes that is an RC
        failsafe (the human's next command drives again); in autonomous mode nobody could stop the car any more,
        so the stop is latched until the driver presses a mode button or Start."""
        s = self.state
        if s.ever_connected and not s.lost and not self.alive(now):
            s.lost = True
            if s.mode == "autonomous":
                s.estop = True
            if not s.estop or s.mode == "autonomous":
                s.reason = "link lost"

    def driving(self, now: float) -> bool:
        """The client's command is what the car does now (manual mode, client alive, no e-stop)."""
        return self.state.mode in MANUAL_MODES and not self.state.estop and self.alive(now)

    def control(self, now: float) -> LinkControl:
        """The link_control message for now: what the DMA (and the web) should do."""
        s = self.state
        a = self.actuation
        drive = self.driving(now)
        return LinkControl(
            mode=s.mode,  # type: ignore[arg-type]  # LinkState.mode is one of MODES
            estop=s.estop,
            reason=s.reason,
            client_alive=self.alive(now),
            steering_duty=s.steering_duty if drive else a.neutral_steering_duty,
            throttle_duty=s.throttle_duty if drive else a.neutral_throttle_duty,
            set_speed_mps=s.set_speed_mps,
            recording=s.recording,
            driver=self.driver(now),
            t_sent=now,
        )


def dma_action(control: LinkControl | None, age_s: float, stale_s: float, run_mode: str) -> DmaAction:
    """What the DMA does this cycle, given the newest link.control (None: never heard) and its age.

    A stale control (the link actor died or hangs) drives nothing in the manual modes (GPIO's watchdog goes
    neutral); in autonomous mode the car keeps the last word it had: driving, or stopped after an e-stop.
    """
    if control is None:
        return "autonomous" if run_mode == "autonomous" else "idle"
    if control.estop:
        return "stop"
    if control.mode == "autonomous":
        return "autonomous"
    if age_s > stale_s:
        return "idle"
    return "forward" if control.client_alive else "stop"
