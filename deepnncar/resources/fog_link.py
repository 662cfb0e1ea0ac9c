"""Addresses, keys and Buses of the links to fog devices (CurveZMQ, allow-list on the fog side).

A fog process started with `--listen tcp://HOST:PORT` serves RL decisions (`fog.rl.decide`) on PORT and task
moves/pings (`fog.control`) on PORT + 1. Key layout made by `deepnncar keys --out DIR`:
DIR/car.key(_secret) the car's pair, DIR/<fog>.key(_secret) each fog device's pair, DIR/clients/car.key the
fog devices' allow-list of clients.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

from deepnncar.errors import UserError
from deepnncar.messaging.bus import Bus, TcpLink
from deepnncar.messaging.curve import CurveClient, CurveServer
from deepnncar.resources.fog import FogDevice

CAR_KEY = "car"
DEFAULT_FOG_KEY = "fog"
CLIENTS_DIR = "clients"
_TCP = re.compile(r"^tcp://(?P<host>[^:/]+|\[[0-9a-fA-F:]+\]):(?P<port>[0-9]{1,5})$")


def fog_addresses(address: str) -> tuple[str, str]:
    """(decide address, control address) of a fog device listening on `address` (tcp://HOST:PORT)."""
    m = _TCP.match(address)
    if m is None:
        raise UserError(address, "fog address must be tcp://HOST:PORT")
    port = int(m["port"])
    if not 1 <= port <= 65534:
        raise UserError(address, "fog port must be within 1-65534 (PORT + 1 carries the control link)")
    return address, f"tcp://{m['host']}:{port + 1}"


def server_public_key(keys_dir: Path, device_name: str) -> Path:
    """The fog device's public key: <name>.key if it exists, else the shared fog.key."""
    own = Path(keys_dir) / f"{device_name}.key"
    return own if own.exists() else Path(keys_dir) / f"{DEFAULT_FOG_KEY}.key"


def device_bus(runtime_dir: Path | None, owner: str, log: logging.Logger, device: FogDevice, keys_dir: Path) -> Bus:
    """A Bus whose fog.rl.decide / fog.control requesters reach `device`, as the CurveZMQ client `car`."""
    decide, control = fog_addresses(device.address)
    curve = CurveClient(Path(keys_dir) / f"{CAR_KEY}.key_secret", server_public_key(keys_dir, device.name))
    return Bus(
        runtime_dir,
        f"{owner}->{device.name}",
        log,
        tcp={"fog.rl.decide": TcpLink(decide, curve), "fog.control": TcpLink(control, curve)},
    )


def server_bus(
    runtime_dir: Path | None,
    owner: str,
    log: logging.Logger,
    listen: str,
    keys_dir: Path,
    key_name: str = DEFAULT_FOG_KEY,
) -> Bus:
    """The fog side: binds both links as a CurveZMQ server accepting only keys in DIR/clients/."""
    decide, control = fog_addresses(listen)
    curve = CurveServer(Path(keys_dir) / f"{key_name}.key_secret", Path(keys_dir) / CLIENTS_DIR)
    return Bus(
        runtime_dir, owner, log, tcp={"fog.rl.decide": TcpLink(decide, curve), "fog.control": TcpLink(control, curve)}
    )


def check_car_keys(keys_dir: Path, devices: list[FogDevice]) -> None:
    """Fail early, in one line, when the car's key pair or a fog device's public key is missing or unsafe."""
    from deepnncar.messaging.curve import load_public, load_secret

    load_secret(Path(keys_dir) / f"{CAR_KEY}.key_secret")
    for device in devices:
        fog_addresses(device.address)
        load_public(server_public_key(keys_dir, device.name))
