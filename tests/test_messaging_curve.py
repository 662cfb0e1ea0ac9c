"""CurveZMQ on loopback tcp: allowed client talks; unlisted and plain clients are refused; key file hygiene."""

from __future__ import annotations

import os
import stat
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zmq
from wire import make
from zmq.utils.monitor import recv_monitor_message

from deepnncar.errors import UserError
from deepnncar.messages import fields_of
from deepnncar.messaging import curve, registry
from deepnncar.messaging.bus import Bus, TcpLink
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir

GUARD_S = 10.0  # only bounds a broken test; never asserted on


@dataclass(frozen=True)
class Keys:
    server_public: Path
    server_secret: Path
    allowed_public: Path
    allowed_secret: Path
    unlisted_secret: Path
    allow_dir: Path


@pytest.fixture
def keys(tmp_path: Path) -> Keys:
    spub, ssec = curve.generate_keypair(tmp_path / "server", "car")
    apub, asec = curve.generate_keypair(tmp_path / "clients", "desk")
    _, bsec = curve.generate_keypair(tmp_path / "strangers", "intruder")
    allow = tmp_path / "allowed"
    allow.mkdir()
    (allow / "desk.key").write_bytes(apub.read_bytes())
    return Keys(spub, ssec, apub, asec, bsec, allow)


@pytest.fixture
def runtime_dir() -> Iterator[Path]:
    path = create_runtime_dir()
    yield path
    remove_runtime_dir(path)


def _talk(ctx: zmq.Context, server: zmq.Socket, configure: Callable[[zmq.Socket], None]) -> tuple[bytes | None, int]:
    """One REQ client sends b"hi"; pump the server until a reply or a failed handshake. (reply, OR of events)."""
    client = ctx.socket(zmq.REQ)
    client.linger = 0
    monitor = client.get_monitor_socket()
    configure(client)
    client.connect(server.last_endpoint.decode())
    client.send(b"hi")
    failed = zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
    failed |= zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
    reply, events = None, 0
    give_up = time.monotonic() + GUARD_S
    try:
        while time.monotonic() < give_up:
            if server.poll(20):
                assert server.recv() == b"hi"
                server.send(b"ok")
            if client.poll(0):
                reply = client.recv()
                break
            while monitor.poll(0):
                events |= recv_monitor_message(monitor)["event"]
            if events & failed:
                break
    finally:
        client.disable_monitor()
        monitor.close()
        client.close()
    return reply, events


@pytest.fixture
def curve_server(keys: Keys) -> Iterator[tuple[zmq.Context, zmq.Socket]]:
    ctx = zmq.Context()
    auth = curve.start_authenticator(ctx, keys.allow_dir)
    server = ctx.socket(zmq.REP)
    server.linger = 0
    curve.configure_server(server, keys.server_secret)
    server.bind("tcp://127.0.0.1:*")
    yield ctx, server
    server.close()
    auth.stop()
    ctx.term()


def test_allowed_client_talks(keys: Keys, curve_server: tuple[zmq.Context, zmq.Socket]) -> None:
    ctx, server = curve_server
    reply, _ = _talk(ctx, server, lambda s: curve.configure_client(s, keys.allowed_secret, keys.server_public))
    assert reply == b"ok"


def test_unlisted_client_is_refused(keys: Keys, curve_server: tuple[zmq.Context, zmq.Socket]) -> None:
    ctx, server = curve_server
    reply, event = _talk(ctx, server, lambda s: curve.configure_client(s, keys.unlisted_secret, keys.server_public))
    assert reply is None
    assert event & zmq.EVENT_HANDSHAKE_FAILED_AUTH
    assert not server.poll(0)  # the request never reached the server


@pytest.mark.usefixtures("keys")
def test_plain_client_is_refused(curve_server: tuple[zmq.Context, zmq.Socket]) -> None:
    ctx, server = curve_server
    reply, event = _talk(ctx, server, lambda _s: None)
    assert reply is None
    assert event & zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
    assert not server.poll(0)


def test_key_files_modes_and_secret_refusal(keys: Keys) -> None:
    assert stat.S_IMODE(os.stat(keys.server_public).st_mode) == 0o644
    assert stat.S_IMODE(os.stat(keys.server_secret).st_mode) == 0o600
    public, secret = curve.load_secret(keys.server_secret)
    assert len(public) == 40 and len(secret) == 40
    assert curve.load_public(keys.server_public) == public
    assert b"secret-key" not in keys.server_public.read_bytes()
    os.chmod(keys.server_secret, 0o640)
    with pytest.raises(UserError, match=str(keys.server_secret)):
        curve.load_secret(keys.server_secret)
    os.chmod(keys.server_public, 0o600)
    with pytest.raises(UserError, match="no secret-key"):
        curve.load_secret(keys.server_public)


def test_allow_list_must_hold_valid_keys(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UserError, match=r"no \*\.key"):
        curve.allowed_client_keys(empty)
    (empty / "broken.key").write_text('curve\n    public-key = "short"\n')
    with pytest.raises(UserError, match=r"broken\.key"):
        curve.allowed_client_keys(empty)
    with pytest.raises(UserError, match="does not exist"):
        curve.allowed_client_keys(tmp_path / "missing")


def test_bus_tcp_endpoint_with_curve(keys: Keys, runtime_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ep = registry.Endpoint("test.remote", "rep", "steer_request", reply="lec_reply", transport="tcp")
    monkeypatch.setitem(registry.ENDPOINTS_BY_NAME, ep.name, ep)
    server_link = TcpLink("tcp://127.0.0.1:*", curve.CurveServer(keys.server_secret, keys.allow_dir))
    with Bus(runtime_dir, "test-car", tcp={ep.name: server_link}) as car:
        rep = car.replier(ep.name)
        assert rep.address.startswith("tcp://127.0.0.1:") and not rep.address.endswith(":*")

        def serve() -> None:
            msg = rep.recv(GUARD_S * 1000)
            if msg is not None:
                rep.reply(make("lec_reply", {"label": msg.label, "theta_lec": 14.0, "t_done": 1.0}))

        thread = threading.Thread(target=serve)
        thread.start()
        client_link = TcpLink(rep.address, curve.CurveClient(keys.allowed_secret, keys.server_public))
        with Bus(runtime_dir, "test-desk", tcp={ep.name: client_link}) as desk:
            reply = desk.requester(ep.name).request(
                make("steer_request", {"label": 3, "t_request": 1.0, "ring": 0, "slot": 0, "frame_id": 3}), GUARD_S
            )
        thread.join(GUARD_S)
        assert reply is not None and fields_of(reply) == {"label": 3, "theta_lec": 14.0, "t_done": 1.0}
        with Bus(runtime_dir, "test-nolink") as bare, pytest.raises(UserError, match="TcpLink"):
            bare.requester(ep.name)
