"""The dashboard's HTTP side (aiohttp): one page, its assets, GET /api/state, and one WebSocket per page.

Safe by construction (docs/web.md): off loopback every request and socket needs the run's token (query `token`,
the cookie the page gets, or the X-Token header); a WebSocket from another origin is refused (a web page elsewhere
must not drive the car through the user's browser); a bad request is a 4xx and a log line, never a crash.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
import secrets
import time
from importlib import resources
from typing import Any, Protocol
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from deepnncar.errors import BadMessage
from deepnncar.messages import WebInput, spec
from deepnncar.messaging.codec import build
from deepnncar.web.params import WebParams

STATIC_FILES = {"index.html": "text/html", "app.js": "text/javascript", "style.css": "text/css"}
TOKEN_COOKIE = "dnc_token"
MAX_WS_MESSAGE = 16 * 1024  # a web_input is < 1 KB
SEND_POLL_S = 0.01
LOG_FIRST, LOG_EVERY = 10, 100  # per peer: the first bad inputs are logged, then one in LOG_EVERY


class Source(Protocol):
    """What the page shows and where its input goes: the live stack (actors/web.py) or a replay."""

    def hello(self) -> dict[str, Any]: ...
    def snapshot(self, session: int) -> dict[str, Any]: ...
    def history(self) -> tuple[int, dict[str, Any]]: ...
    def frame(self) -> tuple[int, bytes | None]: ...
    def connect(self, session: int) -> None: ...
    def disconnect(self, session: int) -> None: ...
    def on_input(self, session: int, msg: WebInput) -> None: ...


class Complaints:
    """Log lines for bad input, rate-limited per peer (a page's socket is a peer of its own)."""

    def __init__(self, log: logging.Logger) -> None:
        self.log = log
        self.counts: dict[str, int] = {}

    def __call__(self, peer: str, what: str) -> None:
        if len(self.counts) > 1024:  # bounded, whoever connects
            self.counts.clear()
        n = self.counts[peer] = self.counts.get(peer, 0) + 1
        if n <= LOG_FIRST or n % LOG_EVERY == 0:
            self.log.warning("web: bad input from %s (%d so far): %s", peer, n, what[:200])


def _peer(request: web.Request) -> str:
    return str(request.remote or "?")


def make_app(source: Source, params: WebParams, log: logging.Logger) -> web.Application:
    complain = Complaints(log)

    @web.middleware
    async def guard(request: web.Request, handler: Any) -> web.StreamResponse:
        if params.token and not _token_ok(request, params.token):
            complain(_peer(request), f"{request.method} {request.path}: missing or wrong token")
            raise web.HTTPForbidden(text="token required: open the URL `deepnncar up` printed\n")
        try:
            return await handler(request)
        except web.HTTPException as exc:
            if exc.status >= 400:
                complain(_peer(request), f"{request.method} {request.path_qs[:80]}: {exc.status} {exc.reason}")
            raise

    async def page(_request: web.Request) -> web.Response:
        response = _static("index.html")
        if params.token:  # the page's own assets and socket then pass without the query
            response.set_cookie(TOKEN_COOKIE, params.token, httponly=True, samesite="Strict")
        return response

    async def asset(request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound()
        return _static(name)

    async def state(_request: web.Request) -> web.Response:
        return web.json_response(source.snapshot(0))

    async def socket(request: web.Request) -> web.StreamResponse:
        if not _same_origin(request):
            complain(_peer(request), f"WebSocket from another origin {request.headers.get('Origin', '')!r}")
            return web.Response(status=403, text="cross-origin WebSocket refused\n")
        ws = web.WebSocketResponse(max_msg_size=MAX_WS_MESSAGE, heartbeat=5.0)
        await ws.prepare(request)
        session = secrets.randbelow(2**32 - 1) + 1
        source.connect(session)
        peer = f"{_peer(request)}#{session:08x}"
        log.info("web: page connected %s", peer)
        sender = asyncio.create_task(_send_loop(ws, source, session, params.telemetry_hz))
        try:
            await ws.send_json({"type": "hello", "session": session, **source.hello()})
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    _on_text(source, session, msg.data, peer, complain)
                elif msg.type == WSMsgType.BINARY:
                    complain(peer, "binary message (the page sends JSON text)")
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionError):
                await sender
            source.disconnect(session)
            log.info("web: page left %s", peer)
        return ws

    app = web.Application(middlewares=[guard], client_max_size=64 * 1024)
    app.router.add_get("/", page)
    app.router.add_get("/static/{name}", asset)
    app.router.add_get("/api/state", state)
    app.router.add_get("/ws", socket)
    return app


def _static(name: str) -> web.Response:
    body = resources.files("deepnncar.web").joinpath("static", name).read_bytes()
    return web.Response(body=body, content_type=STATIC_FILES[name], headers={"Cache-Control": "no-store"})


def _token_ok(request: web.Request, token: str) -> bool:
    given = request.query.get("token") or request.cookies.get(TOKEN_COOKIE) or request.headers.get("X-Token") or ""
    return hmac.compare_digest(given.encode(), token.encode())


def _same_origin(request: web.Request) -> bool:
    origin = request.headers.get("Origin")
    return origin is None or urlsplit(origin).netloc == request.host


def _on_text(source: Source, session: int, text: str, peer: str, complain: Complaints) -> None:
    try:
        msg = build(spec("web_input"), json.loads(text))
    except (ValueError, BadMessage) as exc:  # json.JSONDecodeError is a ValueError
        complain(peer, str(exc))
        return
    source.on_input(session, msg)  # type: ignore[arg-type]  # build() returns the declared class


async def _send_loop(ws: web.WebSocketResponse, source: Source, session: int, telemetry_hz: float) -> None:
    """Telemetry at telemetry_hz, every new frame, and the history again after a replay seek."""
    next_telemetry = 0.0
    frame_seq = history_seq = -1
    while not ws.closed:
        now = time.monotonic()
        seq, history = source.history()
        if seq != history_seq:
            history_seq = seq
            await ws.send_json({"type": "history", **history})
        seq, jpeg = source.frame()
        if seq != frame_seq and jpeg is not None:
            frame_seq = seq
            await ws.send_bytes(jpeg)
        if now >= next_telemetry:
            await ws.send_json({"type": "telemetry", **source.snapshot(session)})
            next_telemetry = now + 1.0 / telemetry_hz
        await asyncio.sleep(SEND_POLL_S)


async def start_site(app: web.Application, params: WebParams) -> web.AppRunner:
    runner = web.AppRunner(app, access_log=None)
    await runner.setup()
    await web.TCPSite(runner, params.host, params.port).start()
    return runner
