"""Connecting to the pigpio daemon with a clear error when it is not running."""

from __future__ import annotations

import contextlib

import pigpio

from deepnncar.errors import UserError


def connect_pigpio(host: str, port: int) -> pigpio.pi:
    """A connected pigpio.pi, or UserError naming the daemon.

    pigpio.pi() does not raise when the daemon is down: it prints a hint, sets .connected = False and a later
    call fails with a bare AttributeError. So connect quietly and check.
    """
    pi = pigpio.pi(host, int(port), show_errors=False)
    if not pi.connected:
        raise UserError(f"pigpiod at {host}:{port}", "not running; start it with: sudo pigpiod")
    return pi


def release_pigpio(pi: pigpio.pi) -> None:
    """Stop a pi's notification thread and close its sockets; safe to call twice or on a dead link."""
    with contextlib.suppress(OSError):
        pi.stop()
