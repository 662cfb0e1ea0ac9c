"""Per-process socket helper: one zmq.Context, sockets by registry endpoint name, validation on every receive.

Create a `Bus` inside each actor process (pyzmq contexts do not survive fork). Every receiving wrapper decodes
with `codec.decode` against the registry's message type; a bad message is logged (rate-limited), counted in
`bus.rejected[endpoint]` and dropped, never raised to the actor. Sends validate too and raise `BadMessage` on a
sender bug (e.g. a NaN steering value never reaches the wire).

A Bus and its sockets belong to one thread (zmq sockets are not thread-safe); use one Bus per process.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar, cast

import zmq
from zmq.auth.thread import ThreadAuthenticator
from zmq.backend import zmq_poll

from deepnncar.errors import BadMessage, UserError
from deepnncar.messages import Dims, Error, Msg, spec
from deepnncar.messaging import codec, registry
from deepnncar.messaging.curve import CurveServer, start_authenticator
from deepnncar.messaging.runtime_dir import check_runtime_dir

W = TypeVar("W", bound="BusSocket")  # Bus.poll hands back the wrappers it was given

MAX_WIRE_FRAME_BYTES = 32 * 1024 * 1024  # a peer sending a bigger frame is disconnected by libzmq (MAXMSGSIZE)
MAX_DRAIN = 1000  # recv_latest gives up draining after this many, so a flooding peer cannot starve the actor
LOG_EVERY_S = 5.0  # at most one "rejected" log line per endpoint per this interval
ARRAY_HWM = 4  # queue depth for image-carrying streams: latest-only, and bounds memory (230 KB a frame)
SCALAR_HWM = 100
# An actor may connect before its peer binds (start-up, a restart). libzmq retries an ipc connect only after
# RECONNECT_IVL, 100 ms by default: a subscriber missed what was published in that gap and a request waited it out,
# so a run's first cycle could miss its deadline (docs/results.md, issue 13). On the car's own ipc links a retry is
# one cheap syscall; backing off to 20 ms bounds what a dead peer costs.
IPC_RECONNECT_MS = 5
IPC_RECONNECT_MAX_MS = 20

# Plain ints: pyzmq's flag enums cost a Python-level __and__ per test, on the hot path of every actor
POLLIN = int(zmq.POLLIN)
EVENTS = int(zmq.EVENTS)
NOBLOCK = int(zmq.NOBLOCK)
NOBLOCK_MORE = int(zmq.NOBLOCK) | int(zmq.SNDMORE)

# A received message: an instance of the endpoint's declared class (deepnncar.messages; the codec checked it), or None.
# Typed Any so that a reader names the attributes of that class without a cast at every endpoint.
Received = Any


class SocketSecurity(Protocol):
    """What a TcpLink needs from curve.CurveServer / curve.CurveClient."""

    def apply(self, socket: zmq.Socket) -> None: ...


@dataclass(frozen=True)
class TcpLink:
    """Where a tcp endpoint lives for this process, and its CurveZMQ settings (tcp links are always CURVE).

    The binding side gives e.g. "tcp://0.0.0.0:5570" (or "tcp://127.0.0.1:*" for a free port; read the wrapper's
    `.address` afterwards) and a CurveServer; the connecting side gives the peer's address and a CurveClient.
    """

    address: str
    curve: SocketSecurity


def _deadline(timeout_ms: float | None) -> float | None:
    return None if timeout_ms is None or timeout_ms < 0 else time.monotonic() + timeout_ms / 1000.0


def _remaining_ms(deadline: float | None) -> int | None:
    if deadline is None:
        return None
    return max(0, int((deadline - time.monotonic()) * 1000.0 + 0.999))


def poll_sockets(sockets: Sequence[zmq.Socket], timeout_ms: int | None) -> set[zmq.Socket]:
    """The sockets with a message waiting, waiting up to `timeout_ms` (None: forever): libzmq's poll, called
    directly (zmq.Poller builds its lists and flag enums in Python on every call)."""
    timeout = -1 if timeout_ms is None else timeout_ms
    return {sock for sock, events in zmq_poll([(sock, POLLIN) for sock in sockets], timeout) if events & POLLIN}


class BusSocket:
    """A socket on one registry endpoint. `.socket` is the raw zmq socket (for zmq.Poller / Bus.poll)."""

    def __init__(self, bus: Bus, endpoint: registry.Endpoint, socket: zmq.Socket, address: str) -> None:
        self.bus = bus
        self.endpoint = endpoint
        self.name = endpoint.name
        self.address = address
        self._socket = socket
        # small messages as bytes (cheaper than zmq.Frame objects); messages with arrays as frames, not copied
        self._copy = not _carries_arrays(endpoint)

    @property
    def socket(self) -> zmq.Socket:
        return self._socket

    def _recv(self) -> list[Any] | None:
        """The next queued multipart message, or None: readiness is asked first, since a receive that finds
        nothing raises zmq.Again, which costs several times more than the question (drains end that way)."""
        if not cast(int, self._socket.getsockopt(EVENTS)) & POLLIN:
            return None
        try:
            return self._socket.recv_multipart(NOBLOCK, copy=self._copy)
        except zmq.Again:
            return None

    def _send(self, frames: Sequence[codec.Frame]) -> bool:
        """Frame by frame with plain-int flags (send_multipart re-checks every frame and ORs flag enums in Python).
        A multipart message is queued whole or not at all: only its first frame can meet the high-water mark."""
        sock, last = self._socket, len(frames) - 1
        try:
            for i, frame in enumerate(frames):
                sock.send(frame, NOBLOCK_MORE if i < last else NOBLOCK, copy=False)  # pyzmq copies < 64 KiB anyway
        except zmq.Again:
            self.bus.dropped[self.name] += 1
            return False
        return True

    def _decode(self, frames: Sequence[Any], expected: str | set[str]) -> Msg | None:
        try:
            msg = codec.decode(frames, expected, self.bus.dims)
        except BadMessage as exc:
            self.bus._reject(self.name, str(exc))
            return None
        self.bus.handled[self.name] += 1
        return msg


def _carries_arrays(ep: registry.Endpoint) -> bool:
    """Whether a message received on `ep` can carry arrays (a requester receives the reply type)."""
    received = ep.reply if ep.reply is not None and ep.pattern == "rep" else ep.message
    return bool(spec(ep.message).arrays or spec(received).arrays)


class _Sender(BusSocket):
    def send(self, msg: Msg) -> bool:
        """Validate and send; False if dropped because the queue is full. Raises BadMessage on bad content."""
        if msg.type != self.endpoint.message:
            raise BadMessage(f"{self.name} carries {self.endpoint.message!r}, not {msg.type!r}")
        return self._send(codec.encode(msg, self.bus.dims))


class _Waiting(BusSocket):
    def _take(self) -> tuple[bool, Msg | None]:
        """(was anything queued, the decoded message or None if it was bad: counted and dropped)."""
        frames = self._recv()
        if frames is None:
            return False, None
        return True, self._decode(frames, self.endpoint.message)

    def recv(self, timeout_ms: float | None) -> Received:
        """The next good message, waiting up to `timeout_ms` (0: don't wait, None: forever); None on timeout."""
        deadline = _deadline(timeout_ms)
        while True:
            for _ in range(MAX_DRAIN):  # what is already queued, skipping bad messages
                queued, msg = self._take()
                if msg is not None:
                    return msg
                if not queued:
                    break
            if deadline is not None and time.monotonic() >= deadline:
                return None
            poll_sockets([self._socket], _remaining_ms(deadline))


class _Receiver(_Waiting):
    def recv_latest(self, timeout_ms: float | None) -> Received:
        """Latest-only delivery: wait up to `timeout_ms` for one good message, then drain what is queued
        (without blocking) and return the newest. ZMQ_CONFLATE would do this in libzmq but it breaks multipart
        messages (our arrays travel in extra frames), which is why we drain instead."""
        newest = self.recv(timeout_ms)
        if newest is None:
            return None
        for _ in range(MAX_DRAIN):
            queued, msg = self._take()
            if not queued:
                break
            if msg is not None:
                self.bus.superseded[self.name] += 1
                newest = msg
        return newest


class Publisher(_Sender):
    """PUB, binds. `send` never blocks; a slow subscriber loses messages beyond the HWM."""


class Pusher(_Sender):
    """PUSH, connects to the binding puller. `send` never blocks; False when the queue is full."""


class Subscriber(_Receiver):
    """SUB to everything on the endpoint, connects; `recv` / `recv_latest`."""


class Puller(_Receiver):
    """PULL, binds (registry pattern "pull"); `recv` / `recv_latest`."""


class Replier(_Waiting):
    """REP, binds. Call `recv`, then `reply` once. A malformed request is answered with an `error` message, so
    the peer's socket stays usable and our REP state machine never wedges; a request left unanswered is
    answered with `error` on the next `recv`."""

    def __init__(self, bus: Bus, endpoint: registry.Endpoint, socket: zmq.Socket, address: str) -> None:
        super().__init__(bus, endpoint, socket, address)
        self._pending = False
        self._pending_label: int | None = None

    def _send_error(self, reason: str, label: int | None = None) -> None:
        self._send(codec.encode(Error(reason=reason[:200], label=label)))
        self._pending = False
        self._pending_label = None

    def recv(self, timeout_ms: float | None) -> Received:
        """The next good request, waiting up to `timeout_ms` (0: don't wait, None: forever); None on timeout."""
        self._abandon_pending()
        return super().recv(timeout_ms)

    def _abandon_pending(self) -> None:
        """Answer a request the actor left unanswered with `error`: REP cannot receive (nor poll readable) before
        it has replied."""
        if self._pending:
            self.bus.unanswered[self.name] += 1
            self._send_error("request not answered", self._pending_label)

    def _take(self) -> tuple[bool, Msg | None]:
        frames = self._recv()
        if frames is None:
            return False, None
        try:
            msg = codec.decode(frames, self.endpoint.message, self.bus.dims)
        except BadMessage as exc:
            self.bus._reject(self.name, str(exc))
            self._send_error(f"bad request: {exc}")  # REP must answer before it can receive again
            return True, None
        self.bus.handled[self.name] += 1
        self._pending = True
        label = getattr(msg, "label", None)
        self._pending_label = label if isinstance(label, int) else None
        return True, msg

    def reply_error(self, reason: str) -> None:
        """Answer the pending request with an `error` (the requester counts a miss at once, not at its deadline)."""
        if not self._pending:
            raise RuntimeError(f"{self.name}: reply_error() without a pending request")
        self._send_error(reason, self._pending_label)

    def reply(self, msg: Msg) -> bool:
        """Answer the pending request. If the reply is invalid, the peer gets an `error` and BadMessage is raised."""
        if not self._pending:
            raise RuntimeError(f"{self.name}: reply() without a pending request")
        try:
            if msg.type != self.endpoint.reply:
                raise BadMessage(f"{self.name} replies {self.endpoint.reply!r}, not {msg.type!r}")
            frames = codec.encode(msg, self.bus.dims)
        except BadMessage as exc:
            self._send_error(f"server produced an invalid reply: {exc}", self._pending_label)
            raise
        self._pending = False
        self._pending_label = None
        return self._send(frames)


class Requester(BusSocket):
    """Lazy Pirate client (ZMQ guide ch. 4): every request has a deadline; a miss resets the socket.

    The socket is a DEALER speaking REQ's envelope (empty delimiter frame) to the REP server: unlike REQ it lets
    us discard a stale or mislabelled reply and keep waiting, and it has no state machine to wedge. On a miss
    (deadline, `error` reply, malformed reply) it is closed (LINGER 0, dropping queued requests) and recreated.
    """

    def __init__(self, bus: Bus, endpoint: registry.Endpoint, address: str) -> None:
        self._make = lambda: bus._socket(endpoint, zmq.DEALER, bind=False)[0]
        if endpoint.reply is None:
            raise ValueError(f"endpoint {endpoint.name} declares no reply type")
        super().__init__(bus, endpoint, self._make(), address)
        self._reply_type: str = endpoint.reply
        self._accept = {self._reply_type, "error"}

    def _reset(self) -> None:
        self.bus._forget(self._socket)
        self._socket.close(linger=0)
        self._socket = self._make()

    def _miss(self, why: str) -> None:
        self.bus.misses[self.name] += 1
        self.bus._log_limited(f"{self.name}/miss", f"{self.bus.owner}: no reply on {self.name} ({why}); socket reset")
        self._reset()

    def _start(self, msg: Msg) -> list[codec.Frame]:
        """The request's frames (with REQ's empty delimiter); raises BadMessage if the request is invalid."""
        if msg.type != self.endpoint.message:
            raise BadMessage(f"{self.name} takes {self.endpoint.message!r}, not {msg.type!r}")
        return [b"", *codec.encode(msg, self.bus.dims)]

    def _handle_reply(self, label: Any) -> tuple[bool, Msg | None]:
        """Read one queued reply: (finished, reply). Finished with None is a miss (already counted and reset)."""
        raw = self._recv()
        if raw is None:
            return False, None
        if len(raw) < 2 or bytes(raw[0]) != b"":
            self.bus._reject(self.name, "reply without the REQ envelope")
            self._miss("malformed reply")
            return True, None
        msg = self._decode(raw[1:], self._accept)
        if msg is None:
            self._miss("malformed reply")
            return True, None
        got = getattr(msg, "label", None)
        if label is not None and got is not None and got != label:
            self.bus.stale[self.name] += 1  # an old or mislabelled answer: keep waiting for ours
            return False, None
        if isinstance(msg, Error):
            self._miss(f"server error: {msg.reason}")
            return True, None
        return True, msg

    def request(self, msg: Msg, deadline_s: float) -> Received:
        """Send one request and wait at most `deadline_s` seconds (relative) for the reply with the same label.

        Returns None on a miss. Raises BadMessage if the request itself is invalid (nothing is sent then).
        """
        return self.wait(getattr(msg, "label", None), deadline_s) if self.send(msg) else None

    def send(self, msg: Msg) -> bool:
        """Send a request without waiting for it (then `wait`); False, a miss, if the queue is full. Raises
        BadMessage if the request is invalid."""
        if not self._send(self._start(msg)):
            self._miss("send queue full")
            return False
        return True

    def wait(self, label: Any, deadline_s: float) -> Received:
        """The reply to the request sent with `label`, waiting at most `deadline_s` more seconds; None on a miss."""
        deadline = time.monotonic() + max(0.0, deadline_s)
        while True:
            if not poll_sockets([self._socket], _remaining_ms(deadline)):
                self._miss("deadline")
                return None
            finished, reply = self._handle_reply(label)
            if finished:
                return reply


class Bus:
    """All sockets of one process. Counters (collections.Counter keyed by endpoint name; `.total()` sums):
    `handled` good messages received, `rejected` bad ones dropped, `misses` requests without a reply,
    `stale` discarded mislabelled replies, `superseded` messages skipped by recv_latest, `dropped` sends lost
    to a full queue, `unanswered` requests our replier left unanswered."""

    def __init__(
        self,
        runtime_dir: Path | None,
        owner: str,
        log: logging.Logger | None = None,
        *,
        tcp: Mapping[str, TcpLink] | None = None,
        dims: Dims | None = None,
    ) -> None:
        if runtime_dir is not None:  # None: tcp links only (a desk client, a fog server), nothing on disk to leave
            check_runtime_dir(Path(runtime_dir))
        self.runtime_dir = None if runtime_dir is None else Path(runtime_dir)
        self.owner = owner
        self.log = log or logging.getLogger(f"deepnncar.bus.{owner}")
        self.context = zmq.Context()
        self._tcp = dict(tcp or {})
        self.dims: Dims = dict(dims or {})  # sizes of named array dimensions, e.g. the camera's (Config.image_dims)
        self._sockets: list[zmq.Socket] = []
        self._authenticator: ThreadAuthenticator | None = None
        self._last_log: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self._closed = False
        self.handled: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.misses: Counter[str] = Counter()
        self.stale: Counter[str] = Counter()
        self.superseded: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.unanswered: Counter[str] = Counter()
        self._last_to_answer: Requester | None = None  # request_all: whose reply woke us last (it waits on that one)

    # -- sockets ---------------------------------------------------------------------------------------------
    def _address(self, ep: registry.Endpoint) -> str:
        if ep.transport == "ipc":
            if self.runtime_dir is None:
                raise ValueError(f"endpoint {ep.name} is ipc: this bus has no runtime directory (tcp links only)")
            return registry.ipc_address(ep.name, self.runtime_dir)
        link = self._tcp.get(ep.name)
        if link is None:
            raise UserError(ep.name, "tcp endpoint needs an address and CurveZMQ keys: pass Bus(tcp={name: TcpLink})")
        return link.address

    def _socket(
        self, ep: registry.Endpoint, sock_type: int, bind: bool, hwm: int | None = None
    ) -> tuple[zmq.Socket, str]:
        if self._closed:
            raise RuntimeError("bus is closed")
        address = self._address(ep)
        sock = self.context.socket(sock_type)
        sock.linger = 0  # LINGER -1 would make term() hang on exit
        sock.setsockopt(zmq.MAXMSGSIZE, MAX_WIRE_FRAME_BYTES)
        if hwm is not None:
            sock.sndhwm = hwm
            sock.rcvhwm = hwm
        try:
            if ep.transport == "tcp":
                curve = self._tcp[ep.name].curve
                if isinstance(curve, CurveServer) and self._authenticator is None:
                    self._authenticator = start_authenticator(self.context, curve.allowed_clients_dir, self.log)
                curve.apply(sock)
            elif not bind:
                sock.setsockopt(zmq.RECONNECT_IVL, IPC_RECONNECT_MS)
                sock.setsockopt(zmq.RECONNECT_IVL_MAX, IPC_RECONNECT_MAX_MS)
            if bind:
                sock.bind(address)
                address = sock.getsockopt_string(zmq.LAST_ENDPOINT)  # resolves "tcp://...:*" to the real port
            else:
                sock.connect(address)
        except zmq.ZMQError as exc:
            sock.close(linger=0)
            raise UserError(f"{ep.name} ({address})", f"cannot {'bind' if bind else 'connect'}: {exc}") from None
        except BaseException:
            sock.close(linger=0)
            raise
        self._sockets.append(sock)
        return sock, address

    def _forget(self, sock: zmq.Socket) -> None:
        if sock in self._sockets:
            self._sockets.remove(sock)

    @staticmethod
    def _check_pattern(ep: registry.Endpoint, want: str) -> None:
        if ep.pattern != want:
            raise ValueError(f"endpoint {ep.name} is {ep.pattern!r}, not {want!r}")

    @staticmethod
    def _default_hwm(ep: registry.Endpoint) -> int:
        return ARRAY_HWM if spec(ep.message).arrays else SCALAR_HWM

    def publisher(self, name: str, hwm: int | None = None) -> Publisher:
        ep = registry.endpoint(name)
        self._check_pattern(ep, "pub")
        sock, address = self._socket(ep, zmq.PUB, bind=True, hwm=hwm or self._default_hwm(ep))
        return Publisher(self, ep, sock, address)

    def subscriber(self, name: str, hwm: int | None = None) -> Subscriber:
        ep = registry.endpoint(name)
        self._check_pattern(ep, "pub")
        sock, address = self._socket(ep, zmq.SUB, bind=False, hwm=hwm or self._default_hwm(ep))
        sock.setsockopt(zmq.SUBSCRIBE, b"")
        return Subscriber(self, ep, sock, address)

    def replier(self, name: str) -> Replier:
        ep = registry.endpoint(name)
        self._check_pattern(ep, "rep")
        sock, address = self._socket(ep, zmq.REP, bind=True)
        return Replier(self, ep, sock, address)

    def requester(self, name: str) -> Requester:
        ep = registry.endpoint(name)
        self._check_pattern(ep, "rep")
        return Requester(self, ep, self._address(ep))

    def pusher(self, name: str, hwm: int | None = None) -> Pusher:
        ep = registry.endpoint(name)
        self._check_pattern(ep, "pull")
        sock, address = self._socket(ep, zmq.PUSH, bind=False, hwm=hwm or self._default_hwm(ep))
        return Pusher(self, ep, sock, address)

    def puller(self, name: str, hwm: int | None = None) -> Puller:
        ep = registry.endpoint(name)
        self._check_pattern(ep, "pull")
        sock, address = self._socket(ep, zmq.PULL, bind=True, hwm=hwm or self._default_hwm(ep))
        return Puller(self, ep, sock, address)

    def request_all(self, asks: Sequence[tuple[Requester, Msg]], deadline_s: float) -> list[Received]:
        """Send several requests at once (e.g. to the LEC and the OpenCV controller) and wait for all under one
        deadline of `deadline_s` seconds. Each (requester, request) gets its reply or None, in order,
        with `Requester.request`'s rules (label matching, miss -> reset). Raises BadMessage before sending
        anything if any request is invalid."""
        requesters = [req for req, _ in asks]
        if len({id(r) for r in requesters}) != len(requesters):
            raise ValueError("request_all: each requester may appear once")
        frames = [req._start(msg) for req, msg in asks]
        deadline = time.monotonic() + max(0.0, deadline_s)
        results: list[Msg | None] = [None] * len(asks)
        waiting: dict[int, Any] = {}
        for i, ((req, msg), request_frames) in enumerate(zip(asks, frames, strict=True)):
            if req._send(request_frames):
                waiting[i] = getattr(msg, "label", None)
            else:
                req._miss("send queue full")
        while waiting:
            # What is queued already is taken without waiting. Then wait on the reply that came last in the previous
            # call alone: the others come before it and are taken when it wakes us, so one wake-up serves the call
            # instead of one per reply (docs/results.md, issue 13). The deadline is the same for all.
            ready = self._ready([requesters[i] for i in waiting], 0)
            if not ready:
                last = self._last_to_answer
                pending = [requesters[i] for i in waiting]
                watch = [last] if last is not None and any(r is last for r in pending) else pending
                ready = self._ready(watch, _remaining_ms(deadline))
                if not ready and len(watch) < len(pending):
                    ready = self._ready(pending, 0)
                if not ready:
                    break
                woke = True
            else:
                woke = False
            for i in list(waiting):
                if requesters[i] in ready:
                    finished, reply = requesters[i]._handle_reply(waiting[i])
                    if finished:
                        results[i] = reply
                        del waiting[i]
                        if woke:
                            self._last_to_answer = requesters[i]
        for i in waiting:
            requesters[i]._miss("deadline")
        return results

    @staticmethod
    def _ready(requesters: Sequence[Requester], timeout_ms: int | None) -> list[Requester]:
        ready = poll_sockets([r.socket for r in requesters], timeout_ms)
        return [r for r in requesters if r.socket in ready]

    # -- polling, logging, shutdown --------------------------------------------------------------------------
    def poll(self, wrappers: Iterable[W], timeout_ms: float | None) -> list[W]:
        """The wrappers with a message waiting (it may still turn out bad: then their recv(0) returns None).

        Polling a Replier that still holds an unanswered request answers that request with `error` first
        (a REP socket never polls readable before it has replied); leave it out of the poll while you work on it.
        """
        wrappers = list(wrappers)
        for w in wrappers:
            if isinstance(w, Replier):
                w._abandon_pending()
        timeout = None if timeout_ms is None or timeout_ms < 0 else int(timeout_ms)
        ready = poll_sockets([w.socket for w in wrappers], timeout)
        return [w for w in wrappers if w.socket in ready]

    def _log_limited(self, name: str, line: str) -> None:
        now = time.monotonic()
        last = self._last_log.get(name)
        if last is not None and now - last < LOG_EVERY_S:
            self._suppressed[name] += 1
            return
        extra = f" (+{self._suppressed[name]} similar since last report)" if self._suppressed[name] else ""
        self.log.warning("%s%s", line, extra)
        self._last_log[name] = now
        self._suppressed[name] = 0

    def _reject(self, name: str, reason: str) -> None:
        self.rejected[name] += 1
        self._log_limited(name, f"{self.owner}: dropped bad message on {name}: {reason}")

    def close(self) -> None:
        """Close every socket (LINGER 0), stop the authenticator, term the context. Idempotent, never hangs."""
        if self._closed:
            return
        self._closed = True
        for sock in self._sockets:
            sock.close(linger=0)
        self._sockets.clear()
        if self._authenticator is not None:
            self._authenticator.stop()
            self._authenticator = None
        self.context.destroy(linger=0)  # also closes raw sockets an actor made on bus.context, so term can't hang

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
