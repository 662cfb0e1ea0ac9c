"""Socket fuzzing of every actor's endpoints (scripts/fuzz_endpoints.py, tests/test_fuzz_endpoints.py).

Each actor runs alone (`python -m deepnncar.actors NAME`) in a private runtime directory; the fuzzer takes the other
side of every endpoint the actor uses: it binds the streams the actor subscribes to and the REP servers it asks
(as a ROUTER), connects to the REP/PULL sockets the actor binds, and binds the heartbeat PULL (whose `rejected`
counts are the actor's own tally) and the simulated car's `world.pwm` (what the car receives from GPIO).

Messages come from a seeded generator (`fuzz_message`): random bytes, truncated multipart, wrong schema version,
unknown type, wrong field types, NaN/inf, oversized payloads — all must be rejected — and valid messages with
extreme values and replayed / out-of-order labels, which must be accepted and handled.

The link actor's `link.command` and the fog server's `fog.rl.decide` / `fog.control` are CurveZMQ tcp endpoints: the
fuzzer holds an allow-listed client key (keys made for the run, as `deepnncar keys` lays them out), so the garbage
gets past the handshake to the process itself (an unknown key gets nothing: tests/test_security.py). The fog server
(`deepnncar fog`) is not an actor and sends no heartbeats: its tally of rejections is the `error` replies "bad
request: ..." it answers, and it is alive when it answers a valid ping on `fog.control` after the fuzz.
"""

from __future__ import annotations

import contextlib
import functools
import math
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import msgspec.inspect as mi
import numpy as np
import zmq

from deepnncar.config import Config
from deepnncar.errors import BadMessage
from deepnncar.messages import SPECS, CommandMsg, Dims, Error, Heartbeat, Msg, Pwm, RlControl, Spec
from deepnncar.messaging import codec, registry
from deepnncar.messaging.codec import build
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir, resolved_config_path
from deepnncar.runtime.process_config import ACTORS, ACTORS_BY_NAME

BAD_KINDS = ("random_bytes", "truncated", "wrong_version", "unknown_type", "wrong_type", "nan_inf", "oversized")
GOOD_KINDS = ("valid_extreme", "replayed_label")

DEFAULT_DIMS: Dims = Config().image_dims()  # the fuzzed actors run the default config's camera
FOG = "fog"  # not an actor: `deepnncar fog`, the process on a fog device
FOG_ROLES: dict[str, tuple[str, ...]] = {"rep": ("fog.rl.decide", "fog.control")}
TCP_PEERS = {"link": ("link.command",), FOG: FOG_ROLES["rep"]}  # the tcp endpoints we reach as a CURVE client
# the web actor's input is a browser over HTTP (docs/web.md), not a ZeroMQ endpoint
FUZZED = (*(a.name for a in ACTORS if a.name != "web"), FOG)


def fuzz_roles(actor: str) -> dict[str, tuple[str, ...]]:
    """Which side of which endpoint the actor is on, from its ActorSpec. "sub": the actor subscribes (we bind PUB);
    "rep": the actor binds REP (we connect DEALER); "req": the actor asks (we bind ROUTER and answer); "pull": the
    actor binds PULL (we connect PUSH). Its own publishers and pushers are not inputs. Every actor also pushes
    heartbeats, which we pull. A tcp endpoint is fuzzed only where we hold a client key for it (TCP_PEERS)."""
    if actor == FOG:
        return FOG_ROLES
    spec = ACTORS_BY_NAME[actor]

    def reachable(name: str) -> bool:
        return registry.endpoint(name).transport == "ipc" or name in TCP_PEERS.get(actor, ())

    found: dict[str, list[str]] = {}
    sides = ((spec.uses, {"pub": "sub", "rep": "req"}), (spec.binds, {"rep": "rep", "pull": "pull"}))
    for names, role_of in sides:
        for name in filter(reachable, names):
            role = role_of.get(registry.endpoint(name).pattern)
            if role is not None:
                found.setdefault(role, []).append(name)
    return {role: tuple(names) for role, names in found.items()}


# --- the generator ---------------------------------------------------------------------------------------------
def _plain_type(t: mi.Type) -> mi.Type:
    """An optional field's type without its None."""
    if isinstance(t, mi.UnionType):
        return next(m for m in t.types if not isinstance(m, mi.NoneType))
    return t


def _valid_value(t: mi.Type, rng: np.random.Generator, extreme: bool) -> Any:
    t = _plain_type(t)
    if isinstance(t, mi.BoolType):
        return bool(rng.integers(2))
    if isinstance(t, mi.IntType):
        lo = t.ge if t.ge is not None else -(2**31)
        hi = min(t.le if t.le is not None else 2**31, 2**62)
        if extreme:
            return int(rng.choice([lo, hi]))
        return int(rng.integers(lo, min(hi, lo + 10**6) + 1))
    if isinstance(t, mi.FloatType):
        flo = max(t.ge if t.ge is not None else (t.gt + 1e-6 if t.gt is not None else -1e6), -1e6)
        fhi = min(t.le if t.le is not None else 1e6, 1e6)
        if extreme:
            return float(rng.choice([flo, fhi]))
        return float(rng.uniform(flo, fhi))
    if isinstance(t, mi.LiteralType):
        return str(rng.choice(sorted(map(str, t.values))))
    if isinstance(t, mi.StrType):
        max_len = t.max_length if t.max_length is not None else 256
        return "x" * int(rng.integers(0, max_len + 1 if extreme else 8))
    if isinstance(t, mi.ListType):
        n = int(rng.integers(0, min(t.max_length or 4096, 16) + 1))
        return [_valid_value(t.item_type, rng, extreme) for _ in range(n)]
    raise TypeError(f"no generator for {t!r}")


def field_types(sch: Spec) -> dict[str, mi.Type]:
    """The scalar fields' types as msgspec reads the declaration (constraints included)."""
    return dict(_field_types(sch.name))


@functools.cache
def _field_types(name: str) -> tuple[tuple[str, mi.Type], ...]:
    sch = SPECS[name]
    info = mi.type_info(sch.cls)
    assert isinstance(info, mi.StructType)
    return tuple((f.name, f.type) for f in info.fields if f.name in sch.fields)


def valid_fields(sch: Spec, rng: np.random.Generator, extreme: bool = False) -> dict[str, Any]:
    return {k: _valid_value(t, rng, extreme) for k, t in field_types(sch).items()}


def valid_arrays(sch: Spec, rng: np.random.Generator, dims: Dims | None = None) -> dict[str, np.ndarray]:
    dims = DEFAULT_DIMS if dims is None else dims
    out = {}
    for name, spec in sch.arrays.items():
        shape = tuple(d if d is not None else 4 for d in spec.want(dims))
        out[name] = rng.integers(0, 256, size=shape, dtype=np.uint8).astype(spec.dtype)
    return out


def valid_message(sch: Spec, rng: np.random.Generator, extreme: bool = False, dims: Dims | None = None) -> Msg:
    return build(sch, valid_fields(sch, rng, extreme), valid_arrays(sch, rng, dims))


def _raw(msg_type: Any, version: Any, fields: Any, arrays: list[dict[str, Any]]) -> bytes:
    return msgpack.packb({"t": msg_type, "v": version, "f": fields, "a": arrays}, use_bin_type=True)


def _meta(sch: Spec, arrays: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    return [{"n": n, "d": s.dtype, "s": list(arrays[n].shape)} for n, s in sch.arrays.items()]


def _wrong_type(t: mi.Type, rng: np.random.Generator) -> Any:
    t = _plain_type(t)
    if isinstance(t, mi.FloatType):
        choices: list[Any] = ["1.0", [1.0], True, {"x": 1}]
    elif isinstance(t, mi.IntType):
        choices = [1.5, "1", True, [1], 2**64 - 1]
    elif isinstance(t, mi.BoolType):
        choices = [1, "true", 0.0, [True]]
    elif isinstance(t, mi.StrType | mi.LiteralType):
        choices = [1, 2.5, ["a"], False]
    else:
        choices = ["list", 3, {"a": [1]}, [None]]
    return choices[int(rng.integers(len(choices)))]


def fuzz_message(msg_type: str, kind: str, rng: np.random.Generator, label: int | None = None) -> list[bytes]:
    """One message of `kind` for an endpoint carrying `msg_type` (frames as bytes)."""
    sch = SPECS[msg_type]
    types = field_types(sch)
    fields = valid_fields(sch, rng, extreme=kind == "valid_extreme")
    if label is not None and "label" in sch.fields:
        fields["label"] = label
    arrays = valid_arrays(sch, rng)
    good = [bytes(f) for f in codec.encode(build(sch, fields, arrays))]
    if kind in GOOD_KINDS:
        return good
    meta = _meta(sch, arrays)
    version = sch.cls.version
    if kind == "random_bytes":
        return [rng.bytes(int(rng.integers(0, 300))) for _ in range(int(rng.integers(1, 4)))]
    if kind == "truncated":
        cut = int(rng.integers(3))
        if cut == 0 or not sch.arrays:
            return [good[0][: int(rng.integers(0, len(good[0])))], *good[1:]]
        if cut == 1:
            return good[:-1]  # an array frame missing
        return [good[0], good[1][: int(rng.integers(0, len(good[1])))], *good[2:]]
    if kind == "wrong_version":
        wrong = [version + 1, 0, -1, "1", 1.0, None][int(rng.integers(6))]
        return [_raw(msg_type, wrong, fields, meta), *good[1:]]
    if kind == "unknown_type":
        other = ["no-such-type", "", 7, None, next(t for t in SPECS if t != msg_type)][int(rng.integers(5))]
        return [_raw(other, version, fields, meta), *good[1:]]
    if kind == "wrong_type":
        key = sorted(types)[int(rng.integers(len(types)))]
        fields[key] = _wrong_type(types[key], rng)
        return [_raw(msg_type, version, fields, meta), *good[1:]]
    if kind == "nan_inf":
        floats = [k for k, t in types.items() if isinstance(_plain_type(t), mi.FloatType)]
        bad = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
        if floats:
            fields[floats[int(rng.integers(len(floats)))]] = bad
        else:
            fields["__nan__"] = bad  # no float field: an unknown key carrying NaN
        return [_raw(msg_type, version, fields, meta), *good[1:]]
    if kind == "oversized":
        which = int(rng.integers(3))
        if which == 0:
            return [rng.bytes(codec.MAX_HEADER_BYTES + 1024)]
        if which == 1 and sch.arrays:
            return [good[0], rng.bytes(len(good[1]) * 2 + 1), *good[2:]]
        strs = [k for k, t in types.items() if isinstance(_plain_type(t), mi.StrType | mi.LiteralType)]
        key = strs[0] if strs else sorted(types)[0]
        fields[key] = "y" * 60_000
        return [_raw(msg_type, version, fields, meta), *good[1:]]
    raise ValueError(f"unknown fuzz kind {kind!r}")


def is_rejected_by_codec(frames: list[bytes], msg_type: str) -> bool:
    try:
        codec.decode(frames, msg_type)
    except BadMessage:
        return True
    return False


# --- one actor under fuzz --------------------------------------------------------------------------------------
@dataclass
class EndpointResult:
    endpoint: str
    role: str
    sent: Counter[str] = field(default_factory=Counter)  # per kind

    @property
    def sent_bad(self) -> int:
        return sum(n for k, n in self.sent.items() if k in BAD_KINDS)


@dataclass
class ActorResult:
    actor: str
    endpoints: list[EndpointResult]
    rejected: int = 0  # the actor's own count (last heartbeat)
    handled: int = 0
    alive: bool = False
    exit_code: int | None = None
    heartbeats_after: int = 0
    pwm_seen: int = 0  # world.pwm messages from GPIO (the car's PWM)
    pwm_out_of_range: int = 0
    commands_seen: int = 0  # gpio.command from the DMA
    commands_out_of_range: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.alive and self.exit_code == 0 and self.pwm_out_of_range == 0 and self.heartbeats_after > 0


def _config(overrides: dict[str, Any] | None = None, strategy: str = "dw") -> Config:
    from deepnncar.config import load_config

    return load_config(None, {"hal": "sim", "run.strategy": strategy, **(overrides or {})})


def _free_ports(n: int) -> int:
    """A port P with P..P+n-1 free on loopback (the link binds P, P+1, P+2; a fog device P, P+1)."""
    import socket

    for _ in range(50):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = int(probe.getsockname()[1])
        if port + n > 65535:
            continue
        try:
            held = []
            for k in range(n):
                sock = socket.socket()
                held.append(sock)
                sock.bind(("127.0.0.1", port + k))
        except OSError:
            continue
        finally:
            for sock in held:
                sock.close()
        return port
    raise RuntimeError("no free run of ports")


@dataclass
class TcpPeer:
    """Where a tcp endpoint of the process under fuzz listens, and our CURVE client key for it."""

    address: str
    client_secret: Path
    server_public: Path


def _tcp_setup(actor: str, base: Path) -> tuple[dict[str, Any], dict[str, TcpPeer], list[str]]:
    """Keys, config overrides, tcp peers and extra command-line arguments for the link actor and the fog server."""
    from deepnncar.messaging.curve import generate_keypair

    keys = base / f"keys-{actor}"
    keys.mkdir(mode=0o700, exist_ok=True)
    if actor == "link":
        from deepnncar.link import ALLOWED_CLIENTS, SERVER_PUBLIC, link_addresses

        generate_keypair(keys, SERVER_PUBLIC.removesuffix(".key"))
        client_public, client_secret = generate_keypair(keys / "fuzzer", "fuzzer")
        (keys / ALLOWED_CLIENTS).mkdir(exist_ok=True)
        (keys / ALLOWED_CLIENTS / client_public.name).write_bytes(client_public.read_bytes())
        bind = f"tcp://127.0.0.1:{_free_ports(3)}"
        commands = link_addresses(bind)[0]
        peer = TcpPeer(commands, client_secret, keys / SERVER_PUBLIC)
        # a fuzzed "record" request makes the link record: into the run's folder, not the working directory
        overrides = {"link.bind": bind, "link.keys_dir": str(keys), "link.dataset_dir": str(keys / "dataset")}
        return overrides, {"link.command": peer}, []
    if actor == FOG:
        from deepnncar.commands.keys import make_keys
        from deepnncar.resources.fog_link import CAR_KEY, DEFAULT_FOG_KEY, fog_addresses

        make_keys(keys, [DEFAULT_FOG_KEY])
        listen = f"tcp://127.0.0.1:{_free_ports(2)}"
        decide, control = fog_addresses(listen)
        secret, public = keys / f"{CAR_KEY}.key_secret", keys / f"{DEFAULT_FOG_KEY}.key"
        peers = {"fog.rl.decide": TcpPeer(decide, secret, public), "fog.control": TcpPeer(control, secret, public)}
        # --no-restart: a crash under fuzz must show, not be hidden by the fog command's own restarts
        return {}, peers, ["--listen", listen, "--keys", str(keys), "--no-restart"]
    # rl binds rl.control, and the world pulls world.cpu_load, only with the resource manager on
    return ({"rm.enabled": True} if actor in ("rm", "rl", "world") else {}), {}, []


class ActorUnderFuzz:
    def __init__(self, actor: str, base: Path, seed: int) -> None:
        self.actor = actor
        self.rng = np.random.default_rng(seed)
        self.runtime_dir = create_runtime_dir(base)
        self.ctx = zmq.Context()
        self.socks: list[zmq.Socket] = []
        self.proc: subprocess.Popen[bytes] | None = None
        self.last_beat: Heartbeat | None = None
        self.beats = 0
        self.tcp: dict[str, TcpPeer] = {}
        self.bad_request_replies = 0  # the fog server's answers "bad request: ...": its own tally
        self._ping_label = 0

    def _sock(self, kind: int, name: str, bind: bool) -> zmq.Socket:
        s = self.ctx.socket(kind)
        s.linger = 0
        s.sndhwm = s.rcvhwm = 100_000
        peer = self.tcp.get(name)
        if peer is not None:  # a CurveZMQ endpoint of the process: connect as an allow-listed client
            from deepnncar.messaging.curve import configure_client

            configure_client(s, peer.client_secret, peer.server_public)
            address = peer.address
        else:
            address = registry.ipc_address(name, self.runtime_dir)
        s.bind(address) if bind else s.connect(address)
        self.socks.append(s)
        return s

    def start(self, log: Any) -> None:
        overrides, self.tcp, extra = _tcp_setup(self.actor, self.runtime_dir.parent)
        cfg = _config(overrides)
        self.limits = cfg.actuation
        resolved_config_path(self.runtime_dir).write_text(cfg.model_dump_json())
        self.heartbeats = self._sock(zmq.PULL, "supervisor.heartbeat", bind=True)
        self.pwm = self._sock(zmq.PULL, "world.pwm", bind=True) if self.actor == "gpio" else None
        roles = fuzz_roles(self.actor)
        self.pubs = {n: self._sock(zmq.PUB, n, bind=True) for n in roles.get("sub", ())}
        self.routers = {n: self._sock(zmq.ROUTER, n, bind=True) for n in roles.get("req", ())}
        if self.actor == FOG:
            cmd = [sys.executable, "-m", "deepnncar.cli", FOG, *extra]
        else:
            cmd = [sys.executable, "-m", "deepnncar.actors", self.actor, "--runtime-dir", str(self.runtime_dir)]
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=log, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        if self.actor == FOG:
            self.dealers = {n: self._sock(zmq.DEALER, n, bind=False) for n in roles.get("rep", ())}
            while not self.ping() and time.monotonic() < deadline and self.proc.poll() is None:
                time.sleep(0.2)
            self.beats = int(self.ping())
        while self.beats == 0 and time.monotonic() < deadline and self.proc.poll() is None:
            self.pump(100)
        if self.beats == 0:
            raise RuntimeError(f"{self.actor} did not start")
        if self.actor == FOG:
            self.pushers: dict[str, zmq.Socket] = {}
            self.commands = None
            return
        # connect to what the actor binds only now that it has bound it
        self.dealers = {n: self._sock(zmq.DEALER, n, bind=False) for n in roles.get("rep", ())}
        self.pushers = {n: self._sock(zmq.PUSH, n, bind=False) for n in roles.get("pull", ())}
        # what the process under fuzz still sends on: the DMA's commands to GPIO, the link's control to the DMA
        output = {"dma": "gpio.command", "link": "link.control"}.get(self.actor)
        self.commands = self._sock(zmq.SUB, output, bind=False) if output is not None else None
        if self.commands is not None:
            self.commands.setsockopt(zmq.SUBSCRIBE, b"")
        self.pump(500)  # let subscriptions propagate (slow joiner)

    def pump(self, timeout_ms: int, result: ActorResult | None = None) -> None:
        """Read heartbeats, the car's PWM and the DMA's commands; answer the DMA's requests."""
        poller = zmq.Poller()
        watched = [self.heartbeats, *(s for s in (self.pwm, getattr(self, "commands", None)) if s is not None)]
        watched += list(self.routers.values())
        for s in watched:
            poller.register(s, zmq.POLLIN)
        deadline = time.monotonic() + timeout_ms / 1000
        while True:
            ready = dict(poller.poll(max(0, int((deadline - time.monotonic()) * 1000))))
            if not ready:
                return
            for s in ready:
                while True:
                    try:
                        frames = s.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    self._on(s, frames, result)
            if time.monotonic() >= deadline:
                return

    def _on(self, s: zmq.Socket, frames: list[bytes], result: ActorResult | None) -> None:
        if s is self.heartbeats:
            beat = codec.decode(frames, "heartbeat")
            assert isinstance(beat, Heartbeat)
            self.last_beat = beat
            self.beats += 1
        elif s is self.pwm:
            pwm = codec.decode(frames, "pwm")
            assert isinstance(pwm, Pwm)
            if result is not None:
                result.pwm_seen += 1
                result.pwm_out_of_range += not self.limits.in_range(pwm.steering_duty, pwm.throttle_duty)
        elif s is getattr(self, "commands", None) and self.actor == "link":
            codec.decode(frames, "link_control")
            if result is not None:
                result.commands_seen += 1
        elif s is getattr(self, "commands", None):
            cmd = codec.decode(frames, "command")
            assert isinstance(cmd, CommandMsg)
            if result is not None:
                result.commands_seen += 1
                steering_ok = self.limits.in_range(cmd.steering_duty, self.limits.neutral_throttle_duty)
                result.commands_out_of_range += not cmd.stop and not steering_ok
        else:
            self._answer(s, frames, result)

    def _answer(self, router: zmq.Socket, frames: list[bytes], result: ActorResult | None) -> None:
        """The DMA asked us (a fake REP server): half the time a valid reply, else a fuzzed one."""
        name = next(n for n, r in self.routers.items() if r is router)
        ep = registry.endpoint(name)
        assert ep.reply is not None
        ident, empty, *body = frames
        try:
            label = int(getattr(codec.decode(body, ep.message), "label"))  # noqa: B009  # the asked endpoints carry one
        except (BadMessage, ValueError, AttributeError):
            return
        kinds = (*BAD_KINDS, *GOOD_KINDS)
        fuzzing = result is not None  # while starting up, answer properly
        kind = kinds[int(self.rng.integers(len(kinds)))] if fuzzing and self.rng.random() < 0.5 else "valid"
        if kind == "valid":
            reply = fuzz_message(ep.reply, "replayed_label", self.rng, label)  # a plain valid reply
        else:
            if kind == "replayed_label":
                label = max(0, label - int(self.rng.integers(1, 4)))  # an old answer
            reply = fuzz_message(ep.reply, kind, self.rng, label)
        router.send_multipart([ident, empty, *reply])
        if result is not None:
            er = next(e for e in result.endpoints if e.endpoint == name)
            er.sent[kind] += 1

    def fuzz(self, per_endpoint: int, result: ActorResult) -> None:
        kinds = (*BAD_KINDS, *GOOD_KINDS)
        streams: list[tuple[str, str, Callable[[list[bytes]], object]]] = []
        for n, s in self.pubs.items():
            streams.append((n, "sub", s.send_multipart))
        for n, s in self.pushers.items():
            streams.append((n, "pull", s.send_multipart))
        for n, s in self.dealers.items():
            streams.append((n, "rep", _as_request(s)))
        results = {n: EndpointResult(n, role) for n, role, _ in streams}
        result.endpoints.extend(results.values())
        result.endpoints.extend(EndpointResult(n, "req") for n in self.routers)
        label = 1
        for i in range(per_endpoint):
            for name, _role, send in streams:
                ep = registry.endpoint(name)
                kind = kinds[int(self.rng.integers(len(kinds)))]
                if kind == "replayed_label":
                    label = max(0, label + int(self.rng.integers(-3, 2)))  # repeats and steps back
                else:
                    label += 1
                send(fuzz_message(ep.message, kind, self.rng, label))
                results[name].sent[kind] += 1
            self._drain_dealers()
            if i % 20 == 19:
                self.pump(15, result)  # pace: the actor's queues are short (latest-only image streams)
        end = time.monotonic() + (20.0 if self.routers else 2.0)
        while time.monotonic() < end and (
            self.routers and sum(e.sent.total() for e in result.endpoints if e.role == "req") < per_endpoint
        ):
            self.pump(50, result)  # the DMA asks at its own pace: keep answering until enough replies went out
        self.pump(1500, result)

    def _drain_dealers(self) -> None:
        for s in self.dealers.values():
            with contextlib.suppress(zmq.Again):
                while True:
                    frames = s.recv_multipart(zmq.NOBLOCK)
                    self._count_bad_request(frames[1:])

    def _count_bad_request(self, frames: list[bytes]) -> None:
        try:
            msg = codec.decode(frames, "error")
        except BadMessage:
            return
        self.bad_request_replies += isinstance(msg, Error) and msg.reason.startswith("bad request")

    def ping(self, timeout_s: float = 2.0) -> bool:
        """The fog server answers a valid ping on fog.control (its liveness: it sends no heartbeats)."""
        sock = self.dealers["fog.control"]
        self._drain_dealers()
        self._ping_label += 1
        ping = RlControl(op="ping", label=self._ping_label, t_request=time.monotonic())
        sock.send_multipart([b"", *codec.encode(ping)])
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not sock.poll(int(max(1, (deadline - time.monotonic()) * 1000))):
                return False
            frames = sock.recv_multipart()[1:]
            try:
                reply = codec.decode(frames, "rl_control_reply")
            except BadMessage:
                self._count_bad_request(frames)
                continue
            if getattr(reply, "label", None) == self._ping_label:
                return True
        return False

    def finish(self, result: ActorResult) -> None:
        assert self.proc is not None
        beats_before = self.beats
        self.pump(1000, result)
        result.heartbeats_after = self.beats - beats_before
        if self.actor == FOG:
            result.heartbeats_after = int(self.ping())
            result.rejected = self.bad_request_replies
            result.notes.append("fog: rejected = its 'bad request' error replies; alive = a ping answered after")
        result.alive = self.proc.poll() is None
        if self.last_beat is not None:
            result.rejected = self.last_beat.rejected
            result.handled = self.last_beat.handled
        if result.alive:
            self.proc.send_signal(signal.SIGTERM)
        try:
            result.exit_code = self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            result.exit_code = self.proc.wait()
            result.notes.append("did not stop on SIGTERM")

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for s in self.socks:
            s.close(linger=0)
        self.ctx.term()
        remove_runtime_dir(self.runtime_dir)
        import shutil

        for keys in self.runtime_dir.parent.glob(f"keys-{self.actor}"):
            shutil.rmtree(keys, ignore_errors=True)


def _as_request(sock: zmq.Socket) -> Callable[[list[bytes]], object]:
    """Send frames to a REP socket from a DEALER: REQ's empty delimiter first."""
    return lambda frames: sock.send_multipart([b"", *frames])


def fuzz_actor(actor: str, per_endpoint: int, seed: int, base: Path, log_path: Path) -> ActorResult:
    """Start `actor` alone, fuzz every endpoint it uses with `per_endpoint` messages, and stop it."""
    result = ActorResult(actor, [])
    with open(log_path, "ab") as log:
        under = ActorUnderFuzz(actor, base, seed)
        try:
            under.start(log)
            under.fuzz(per_endpoint, result)
            under.finish(result)
        finally:
            under.close()
    return result
