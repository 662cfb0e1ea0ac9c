"""CurveZMQ for the links that leave the car (desk client, fog devices): keys, allow-list, socket setup.

Key files use pyzmq's certificate format (`zmq.auth.load_certificate` reads them): `name.key` holds the public key
(0644), `name.key_secret` both keys (0600). A server only accepts clients whose public key file is in its
allow-list directory; the check runs in a `ThreadAuthenticator` (ZAP handler) on the server's context.
"""

from __future__ import annotations

import datetime
import logging
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator

from deepnncar.atomic import atomic_write
from deepnncar.errors import UserError

_Z85_KEY_LEN = 40  # a 32-byte Curve25519 key in Z85

_BANNER = "#   ****  Generated on {now} by deepnncar  ****\n#   ZeroMQ CURVE {kind} Certificate\n{warning}\n"


def _cert_text(kind: str, public: bytes, secret: bytes | None) -> str:
    warning = "#   DO NOT PROVIDE THIS FILE TO OTHER USERS nor change its permissions.\n" if secret else ""
    text = _BANNER.format(now=datetime.datetime.now().isoformat(timespec="seconds"), kind=kind, warning=warning)
    text += "metadata\ncurve\n"
    text += f'    public-key = "{public.decode("ascii")}"\n'
    if secret:
        text += f'    secret-key = "{secret.decode("ascii")}"\n'
    return text


def generate_keypair(directory: Path, name: str) -> tuple[Path, Path]:
    """Write `directory/name.key` (public, 0644) and `directory/name.key_secret` (0600); returns both paths."""
    if not name or "/" in name or name.startswith("."):
        raise UserError(name or "<empty>", "key name must be a plain file name")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    public, secret = zmq.curve_keypair()
    public_path = directory / f"{name}.key"
    secret_path = directory / f"{name}.key_secret"
    atomic_write(secret_path, _cert_text("**Secret**", public, secret), 0o600)  # never world-readable, not even once
    atomic_write(public_path, _cert_text("Public", public, None))
    return public_path, secret_path


def _load(path: Path) -> tuple[bytes, bytes | None]:
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as exc:
        raise UserError(str(path), f"not a readable CurveZMQ key file ({exc})") from None
    for what, key in (("public", public), ("secret", secret)):
        if key is not None and len(key) != _Z85_KEY_LEN:
            raise UserError(str(path), f"{what} key is not a {_Z85_KEY_LEN}-character Z85 key")
    return public, secret


def load_public(path: Path) -> bytes:
    """The Z85 public key in a `.key` (or `.key_secret`) file."""
    return _load(Path(path))[0]


def load_secret(path: Path) -> tuple[bytes, bytes]:
    """(public, secret) from a `.key_secret` file; refuses a file that group or others can read."""
    path = Path(path)
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError as exc:
        raise UserError(str(path), f"secret key file not accessible ({exc.strerror})") from None
    if mode & 0o077:
        raise UserError(str(path), f"secret key file has mode {mode:04o}; group/others must not read it (chmod 600)")
    public, secret = _load(path)
    if secret is None:
        raise UserError(str(path), "no secret-key in this file (is it the public .key?)")
    return public, secret


def allowed_client_keys(directory: Path) -> list[bytes]:
    """The public keys in the allow-list directory's `*.key` files (each checked); UserError if there are none."""
    directory = Path(directory)
    if not directory.is_dir():
        raise UserError(str(directory), "client allow-list directory does not exist")
    keys = [load_public(p) for p in sorted(directory.glob("*.key"))]
    if not keys:
        raise UserError(str(directory), "client allow-list directory holds no *.key files")
    return keys


def start_authenticator(
    context: zmq.Context, allowed_clients_dir: Path, log: logging.Logger | None = None
) -> ThreadAuthenticator:
    """Start the ZAP handler on `context` accepting only the allow-listed client keys. Call before binding."""
    allowed_client_keys(allowed_clients_dir)  # validate every file first: pyzmq would skip or crash on bad ones
    auth = ThreadAuthenticator(context, log=log or logging.getLogger("deepnncar.curve"))
    auth.start()
    auth.configure_curve(domain="*", location=str(allowed_clients_dir))
    return auth


def configure_server(socket: zmq.Socket, secret_path: Path) -> None:
    """Make `socket` a CURVE server with the keys in `secret_path`. Call before bind; needs start_authenticator."""
    public, secret = load_secret(secret_path)
    socket.curve_secretkey = secret
    socket.curve_publickey = public
    socket.curve_server = True


def configure_client(socket: zmq.Socket, secret_path: Path, server_public_path: Path) -> None:
    """Make `socket` a CURVE client of the server whose public key is in `server_public_path`. Call before connect."""
    public, secret = load_secret(secret_path)
    socket.curve_secretkey = secret
    socket.curve_publickey = public
    socket.curve_serverkey = load_public(server_public_path)


@dataclass(frozen=True)
class CurveServer:
    """Server-side CURVE settings for a tcp endpoint (see bus.TcpLink)."""

    secret_path: Path
    allowed_clients_dir: Path

    def apply(self, socket: zmq.Socket) -> None:
        configure_server(socket, self.secret_path)


@dataclass(frozen=True)
class CurveClient:
    """Client-side CURVE settings for a tcp endpoint (see bus.TcpLink)."""

    secret_path: Path
    server_public_path: Path

    def apply(self, socket: zmq.Socket) -> None:
        configure_client(socket, self.secret_path, self.server_public_path)
