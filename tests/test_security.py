"""Security (issue 8, part 4): CurveZMQ + ZAP allow-list on every tcp:// endpoint, the private ipc runtime
directory, secret key file modes, and a scan of the shipped code for unsafe deserialisation."""

from __future__ import annotations

import ast
import os
import stat
from pathlib import Path

import numpy as np
import pytest
import zmq

from deepnncar.errors import UserError
from deepnncar.lab.fuzz import valid_message
from deepnncar.messages import spec
from deepnncar.messaging import codec, registry
from deepnncar.messaging.bus import Bus, TcpLink
from deepnncar.messaging.curve import CurveServer, configure_client, generate_keypair
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir

REPO = Path(__file__).resolve().parents[1]
TCP_ENDPOINTS = [e for e in registry.ENDPOINTS if e.transport == "tcp"]
WAIT_MS = 1500


@pytest.fixture
def keys(tmp_path: Path) -> dict[str, Path]:
    allowed = tmp_path / "allowed"
    server_pub, server_secret = generate_keypair(tmp_path / "server", "server")
    client_pub, client_secret = generate_keypair(tmp_path / "client", "client")
    _, stranger_secret = generate_keypair(tmp_path / "stranger", "stranger")
    allowed.mkdir()
    (allowed / "client.key").write_bytes(client_pub.read_bytes())
    return {"server_secret": server_secret, "server_public": server_pub, "allowed": allowed,
            "client_secret": client_secret, "stranger_secret": stranger_secret}  # fmt: skip


@pytest.fixture
def runtime_dir() -> Path:
    path = create_runtime_dir()
    yield path
    remove_runtime_dir(path)


def frames_for(msg_type: str) -> list[codec.Frame]:
    rng = np.random.default_rng(8)
    return codec.encode(valid_message(spec(msg_type), rng))


def client_socket(ctx: zmq.Context, ep: registry.Endpoint, address: str, secret: Path | None, keys: dict) -> zmq.Socket:
    kind = {"rep": zmq.DEALER, "pull": zmq.PUSH, "pub": zmq.SUB}[ep.pattern]
    sock = ctx.socket(kind)
    sock.linger = 0
    # A PUSH or DEALER whose handshake was refused has no peer left (libzmq drops a session on a protocol or ZAP
    # error, no reconnect), so a blocking send made after the refusal would wait forever: bound it
    sock.sndtimeo = WAIT_MS
    if secret is not None:
        configure_client(sock, secret, keys["server_public"])
    if kind == zmq.SUB:
        sock.setsockopt(zmq.SUBSCRIBE, b"")
    sock.connect(address)
    return sock


@pytest.mark.skipif(not TCP_ENDPOINTS, reason="no tcp endpoints in the registry")
@pytest.mark.parametrize("ep", TCP_ENDPOINTS, ids=[e.name for e in TCP_ENDPOINTS])
@pytest.mark.parametrize("who", ["allow-listed", "unlisted", "plain"])
def test_tcp_endpoint_requires_curve_and_the_allow_list(
    ep: registry.Endpoint, who: str, keys: dict, runtime_dir: Path
) -> None:
    link = TcpLink("tcp://127.0.0.1:*", CurveServer(keys["server_secret"], keys["allowed"]))
    with Bus(runtime_dir, "server", tcp={ep.name: link}) as server_bus:
        make = {"rep": server_bus.replier, "pull": server_bus.puller, "pub": server_bus.publisher}[ep.pattern]
        server = make(ep.name)
        secret = {"allow-listed": keys["client_secret"], "unlisted": keys["stranger_secret"], "plain": None}[who]
        ctx = zmq.Context()
        try:
            client = client_socket(ctx, ep, server.address, secret, keys)
            got = _through(ep, server, client)
        finally:
            ctx.destroy(linger=0)
    assert got == (who == "allow-listed"), f"{who} client on {ep.name}"


def _through(ep: registry.Endpoint, server: object, client: zmq.Socket) -> bool:
    if ep.pattern in ("rep", "pull"):
        envelope = [b""] if ep.pattern == "rep" else []
        try:
            client.send_multipart([*envelope, *frames_for(ep.message)], copy=True)
        except zmq.Again:  # refused before the send: no peer to queue it for
            return False
        return server.recv(WAIT_MS) is not None  # type: ignore[attr-defined]
    frames = frames_for(ep.message)
    for _ in range(WAIT_MS // 20):  # PUB drops until the (slow-joining) subscriber's handshake is done
        server._send(frames)  # type: ignore[attr-defined]
        if client.poll(20):
            return True
    return False


@pytest.mark.skipif(not TCP_ENDPOINTS, reason="no tcp endpoints in the registry")
def test_tcp_endpoint_without_curve_settings_is_refused(runtime_dir: Path) -> None:
    ep = TCP_ENDPOINTS[0]
    with Bus(runtime_dir, "server") as bus:
        make = {"rep": bus.replier, "pull": bus.puller, "pub": bus.publisher}[ep.pattern]
        with pytest.raises(UserError, match="CurveZMQ"):
            make(ep.name)


def test_world_readable_secret_key_refuses_to_start_a_curve_server(keys: dict, runtime_dir: Path) -> None:
    assert stat.S_IMODE(os.stat(keys["server_secret"]).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(keys["server_public"]).st_mode) == 0o644
    os.chmod(keys["server_secret"], 0o644)
    ep = TCP_ENDPOINTS[0] if TCP_ENDPOINTS else None
    if ep is None:
        pytest.skip("no tcp endpoints in the registry")
    link = TcpLink("tcp://127.0.0.1:*", CurveServer(keys["server_secret"], keys["allowed"]))
    with Bus(runtime_dir, "server", tcp={ep.name: link}) as bus:
        make = {"rep": bus.replier, "pull": bus.puller, "pub": bus.publisher}[ep.pattern]
        with pytest.raises(UserError, match="chmod 600"):
            make(ep.name)


def test_ipc_sockets_live_in_a_0700_runtime_dir(runtime_dir: Path) -> None:
    assert stat.S_IMODE(os.stat(runtime_dir).st_mode) == 0o700
    with Bus(runtime_dir, "x") as bus:
        bus.publisher("gpio.command")
        bus.puller("supervisor.heartbeat")
        socks = list(runtime_dir.glob("*.sock"))
    assert {p.name for p in socks} == {"gpio.command.sock", "supervisor.heartbeat.sock"}
    for ep in registry.ENDPOINTS:
        if ep.transport == "ipc":
            assert registry.ipc_address(ep.name, runtime_dir).startswith(f"ipc://{runtime_dir}/")
    os.chmod(runtime_dir, 0o755)
    with pytest.raises(UserError, match="0700"):
        Bus(runtime_dir, "y")
    os.chmod(runtime_dir, 0o700)


# --- code scan ---------------------------------------------------------------------------------------------------
UNSAFE_MODULES = {"pickle", "cPickle", "dill", "shelve", "marshal", "cloudpickle", "jsonpickle"}
UNSAFE_CALLS = {"eval", "exec", "recv_pyobj", "send_pyobj", "recv_serialized", "unsafe_load", "full_load"}


def unsafe_uses(source: str, filename: str) -> list[str]:
    """pickle-family imports, eval/exec, pyzmq's pickling calls, yaml.load without SafeLoader, np.load with
    allow_pickle=True, torch.load without weights_only=True."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        where = f"{filename}:{getattr(node, 'lineno', 0)}"
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
            if any((n or "").split(".")[0] in UNSAFE_MODULES for n in names):
                found.append(f"{where}: imports {names}")
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
        owner = func.value.id if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) else ""
        kwargs = {k.arg: k.value for k in node.keywords}
        if (isinstance(func, ast.Name) and name in ("eval", "exec")) or name in UNSAFE_CALLS - {"eval", "exec"}:
            found.append(f"{where}: {name}()")
        elif owner == "yaml" and name == "load":
            loader = kwargs.get("Loader") or (node.args[1] if len(node.args) > 1 else None)
            if not (isinstance(loader, ast.Attribute) and loader.attr in ("SafeLoader", "CSafeLoader")):
                found.append(f"{where}: yaml.load without SafeLoader")
        elif owner in ("np", "numpy") and name == "load":
            flag = kwargs.get("allow_pickle")
            if isinstance(flag, ast.Constant) and flag.value is True:
                found.append(f"{where}: np.load(allow_pickle=True)")
        elif owner == "torch" and name == "load":
            flag = kwargs.get("weights_only")
            if not (isinstance(flag, ast.Constant) and flag.value is True):
                found.append(f"{where}: torch.load without weights_only=True")
    return found


def test_scanner_finds_each_unsafe_pattern() -> None:
    bad = (
        "import pickle\nfrom dill import loads\nimport yaml, numpy as np, torch\neval('1')\nexec('x=1')\n"
        "sock.recv_pyobj()\nyaml.load(s)\nyaml.load(s, Loader=yaml.Loader)\nyaml.unsafe_load(s)\n"
        "np.load(p, allow_pickle=True)\ntorch.load(p)\n"
    )
    assert len(unsafe_uses(bad, "bad.py")) == 10
    good = "import yaml, numpy as np\nyaml.safe_load(s)\nyaml.load(s, Loader=yaml.SafeLoader)\nnet.eval()\n" \
           "np.load(p, allow_pickle=False)\ntorch.load(p, weights_only=True)\n"  # fmt: skip
    assert unsafe_uses(good, "good.py") == []


def test_shipped_code_has_no_unsafe_deserialisation() -> None:
    files = [p for d in ("deepnncar", "actors", "hal", "scripts") for p in (REPO / d).rglob("*.py")]
    assert len(files) > 50
    problems = [u for p in files for u in unsafe_uses(p.read_text(), str(p.relative_to(REPO)))]
    assert problems == []
