"""Every endpoint of the stack, in one declarative list (the model is openpilot's services.py).

The producer of a stream binds it; REP servers bind; everyone else connects. On-car links are ipc:// in the
runtime directory; links that leave the car are tcp:// and CurveZMQ-authenticated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

Pattern = Literal["pub", "rep", "pull"]
Transport = Literal["ipc", "tcp", "http"]  # http: served by aiohttp, not ZeroMQ


@dataclass(frozen=True)
class Endpoint:
    name: str
    pattern: Pattern  # the binding side's socket type; the peer uses sub / req / push
    message: str  # schema name of what travels on it (the request, on rep endpoints)
    reply: str | None = None  # schema name of the reply, on rep endpoints
    transport: Transport = "ipc"
    doc: str = ""


ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(
        "camera.image", "pub", "frame", doc="camera actor -> message buffer: newest frame (in its shared-memory ring)"
    ),
    Endpoint("opto.speed", "pub", "speed", doc="opto-coupler actor -> message buffer: measured speed"),
    Endpoint(
        "mba.tick",
        "rep",
        "tick",
        reply="tick_reply",
        doc="DMA sampling tick -> message buffer; reply names the label",
    ),
    Endpoint("mba.sample", "pub", "sample", doc="message buffer -> controllers: labelled frame (ring slot) + speed"),
    Endpoint("cv.steer", "rep", "steer_request", reply="cv_reply", doc="DMA asks the OpenCV controller for label L"),
    Endpoint("lec.steer", "rep", "steer_request", reply="lec_reply", doc="DMA asks the LEC for label L"),
    Endpoint("rl.decide", "rep", "rl_request", reply="rl_reply", doc="DMA asks the RL agent for W_L, W_C, nu_SET"),
    Endpoint(
        "rl.join",
        "rep",
        "rl_join",
        reply="rl_reply",
        doc="DMA asks the local RL agent for label L with the controllers; it answers from their cv.out / lec.out",
    ),
    Endpoint("cv.out", "pub", "cv_reply", doc="OpenCV controller: each answer it gives the DMA, for the RL actor"),
    Endpoint("lec.out", "pub", "lec_reply", doc="LEC: each answer it gives the DMA, for the RL actor"),
    Endpoint("gpio.command", "pub", "command", doc="DMA -> GPIO actor: steering and throttle duty"),
    Endpoint("gpio.actuation", "pub", "actuation", doc="GPIO actor: what was applied, and when"),
    Endpoint("dma.trace", "pub", "trace", doc="DMA: per-cycle trace (label, timestamps, decision)"),
    Endpoint("rm.vmax", "pub", "vmax", doc="resource manager -> DMA: speed cap nu_MAX"),
    Endpoint("supervisor.heartbeat", "pull", "heartbeat", doc="every actor -> supervisor"),
    Endpoint("world.camera", "pub", "image", doc="simulated world -> sim camera stand-in"),
    Endpoint("world.tacho", "pub", "pulses", doc="simulated world -> sim tachometer stand-in"),
    Endpoint("world.pwm", "pull", "pwm", doc="sim PWM stand-in -> simulated world"),
    Endpoint("world.truth", "pub", "truth", doc="simulated world: ground truth and Pi temperature"),
    # --- resource manager: task offloading (docs/resource-manager.md) ---
    Endpoint("rm.offload", "pub", "offload", doc="resource manager -> DMA: run RL onboard or on a fog device"),
    Endpoint(
        "rl.control",
        "rep",
        "rl_control",
        reply="rl_control_reply",
        doc="DMA -> local RL actor: export / import the agent state when the task moves",
    ),
    Endpoint(
        "fog.rl.decide",
        "rep",
        "rl_request",
        reply="rl_reply",
        transport="tcp",
        doc="DMA asks the fog device's RL agent (CurveZMQ; the fog's --listen port)",
    ),
    Endpoint(
        "fog.control",
        "rep",
        "rl_control",
        reply="rl_control_reply",
        transport="tcp",
        doc="RM pings / DMA moves the task to and from a fog device (CurveZMQ; --listen port + 1)",
    ),
    Endpoint(
        "world.cpu_load",
        "pull",
        "cpu_load",
        doc="RM -> simulated world: the stack's CPU load scaled to a Pi 3 (heats the thermal model)",
    ),
    # --- desk client link (docs/client.md) ---
    Endpoint("link.control", "pub", "link_control", doc="link actor -> DMA: mode, e-stop, the client's command"),
    Endpoint(
        "link.command",
        "pull",
        "client_command",
        transport="tcp",
        doc="desk client -> car (CurveZMQ, allow-listed clients): command + heartbeat; car binds port P",
    ),
    Endpoint(
        "link.telemetry",
        "pub",
        "telemetry",
        transport="tcp",
        doc="car -> desk client (CurveZMQ): state and telemetry; car binds port P+1",
    ),
    Endpoint(
        "link.frames",
        "pub",
        "jpeg",
        transport="tcp",
        doc="car -> desk client (CurveZMQ): JPEG camera frames for the live view; car binds port P+2",
    ),
    Endpoint("supervisor.status", "pub", "supervisor_status", doc="supervisor -> web: restarts per actor"),
    # --- web dashboard (docs/web.md) ---
    Endpoint(
        "web.command",
        "pull",
        "client_command",
        doc="web actor -> link actor: the driving browser's commands (each one also its heartbeat)",
    ),
    Endpoint(
        "web.http",
        "rep",
        "web_input",
        transport="http",
        doc="browser <-> web actor (aiohttp, --web HOST:PORT): the page, GET /api/state, and /ws (web_input "
        "JSON in; telemetry JSON and JPEG frames out); a token on every request off loopback",
    ),
)

ENDPOINTS_BY_NAME: dict[str, Endpoint] = {e.name: e for e in ENDPOINTS}


def endpoint(name: str) -> Endpoint:
    try:
        return ENDPOINTS_BY_NAME[name]
    except KeyError:
        raise KeyError(f"no endpoint named {name!r} in the registry") from None


def ipc_address(name: str, runtime_dir: Path) -> str:
    """The ipc:// address of an on-car endpoint inside the private runtime directory."""
    ep = endpoint(name)
    if ep.transport != "ipc":
        raise ValueError(f"endpoint {name} is {ep.transport}, not ipc")
    return f"ipc://{runtime_dir / (name + '.sock')}"
