"""The `web` config section and the address rules of the dashboard (docs/web.md). No heavy imports: every actor
reads the config."""

from __future__ import annotations

import ipaddress
import secrets
import socket

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.errors import UserError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8887  # Donkeycar's web controller port, where its users look first


class WebParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(False, description="run the web dashboard actor (`deepnncar up --web [HOST:]PORT`)")
    host: str = Field(DEFAULT_HOST, description="address the dashboard listens on; off loopback it needs the token")
    port: int = Field(DEFAULT_PORT, ge=1, le=65535, description="dashboard port")
    token: str | None = Field(
        None,
        min_length=16,
        max_length=128,
        description="required on every request and socket when the host is not loopback; `up` makes one per run",
    )
    stream_hz: float = Field(15.0, gt=0.0, le=30.0, description="camera frames (with the LD overlay) per second")
    telemetry_hz: float = Field(10.0, ge=5.0, le=20.0, description="telemetry messages per second")
    jpeg_quality: int = Field(75, ge=10, le=100, description="JPEG quality of streamed frames")
    trail_points: int = Field(3000, ge=10, le=100_000, description="points of the car's trace kept for the map")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_address(text: str) -> tuple[str, int]:
    """`[HOST:]PORT` (or empty: the default) -> (host, port). Bad input is a UserError naming the value."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise UserError(f"--web {text}", "expected [HOST:]PORT with a port in 1..65535")
    if not is_loopback(host) and host not in ("0.0.0.0", "::"):
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise UserError(f"--web {text}", f"{host!r} is not an IP address (or localhost)") from None
    return host, int(port_text)


def new_token(host: str) -> str | None:
    """A fresh token when the dashboard leaves the car (a non-loopback address), None on loopback."""
    return None if is_loopback(host) else secrets.token_urlsafe(24)


def page_url(params: WebParams) -> str:
    host = params.host
    shown = socket.gethostname() if host in ("0.0.0.0", "::") else host  # reachable by name from the desk
    if ":" in shown:
        shown = f"[{shown}]"
    query = f"?token={params.token}" if params.token else ""
    return f"http://{shown}:{params.port}/{query}"


def check_port_free(host: str, port: int) -> None:
    """A taken port is one line and exit 2 at `up`, not an actor restarted forever."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise UserError(f"web {host}:{port}", f"cannot listen: {exc.strerror}") from None


def prepare(params: WebParams, address: str | None) -> WebParams:
    """`--web [HOST:]PORT` (None: as configured) -> enabled params with a fresh token off loopback."""
    host, port = parse_address(address) if address is not None else (params.host, params.port)
    check_port_free(host, port)
    return params.model_copy(
        update={"enabled": True, "host": host, "port": port, "token": params.token or new_token(host)}
    )
