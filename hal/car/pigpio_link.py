"""Connecting to the pigpio daemon with a clear error when it is not running."""

from __future__ import annotations

import contextlib
import socket

import pigpio

from deepnncar.errors import UserError


def connect_pigpio(host: str, port: int) -> pigpio.pi:
    """A connected pigpio.pi, or UserError naming the daemon.

    pigpio.pi() does not raise when the daemon is down: it prints a hint, sets .connected = False and a later
    call fails with a bare AttributeError. So connect quietly and check.
    """
    pi = pigpio.pi(host, int(port), show_errors=False)
    if not pi.connected:
        raise pigpiod_not_running(host, port)
    return pi


def pigpiod_not_running(host: str, port: int) -> UserError:
    return UserError(f"pigpiod at {host}:{port}", "not running; start it with: sudo pigpiod")


def probe_pigpiod(host: str, port: int, timeout_s: float = 1.0) -> None:
    """Check that pigpiod accepts connections, within `timeout_s` (pigpio.pi itself waits without a timeout, which
    for an unreachable remote host is minutes); UserError naming the daemon otherwise."""
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except socket.gaierror:
        raise UserError(f"pigpiod at {host}:{port}", "cannot resolve the host (car.pigpio_host, PIGPIO_ADDR)") from None
    except TimeoutError:
        raise UserError(f"pigpiod at {host}:{port}", f"no answer within {timeout_s:g} s") from None
    except OSError:
        raise pigpiod_not_running(host, port) from None


def release_pigpio(pi: pigpio.pi) -> None:
    """Stop a pi's notification thread and close its sockets; safe to call twice or on a dead link."""
    with contextlib.suppress(OSError):
        pi.stop()
