"""The dashboard's HTTP side without a browser: the token off loopback, the origin check on the socket, bad
requests (4xx and a log line, the server lives on), addresses, and `deepnncar replay` on a recorded run."""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from aiohttp.test_utils import TestClient, TestServer
from stack_helpers import run_up

from deepnncar.errors import UserError
from deepnncar.messages import WebInput
from deepnncar.web.params import WebParams, is_loopback, new_token, page_url, parse_address
from deepnncar.web.server import make_app

TOKEN = "t" * 32


class FakeSource:
    def __init__(self) -> None:
        self.inputs: list[WebInput] = []
        self.connected = 0

    def hello(self) -> dict[str, Any]:
        return {"replay": False, "track": None}

    def snapshot(self, session: int) -> dict[str, Any]:
        return {"mode": "autonomous", "session": session}

    def history(self) -> tuple[int, dict[str, Any]]:
        return 0, {"trail": [], "plot": []}

    def frame(self) -> tuple[int, bytes | None]:
        return 1, b"\xff\xd8jpeg"

    def connect(self, _session: int) -> None:
        self.connected += 1

    def disconnect(self, _session: int) -> None:
        self.connected -= 1

    def on_input(self, _session: int, msg: WebInput) -> None:
        self.inputs.append(msg)


async def _client(source: FakeSource, token: str | None) -> TestClient:
    params = WebParams(enabled=True, host="0.0.0.0" if token else "127.0.0.1", token=token)
    client = TestClient(TestServer(make_app(source, params, logging.getLogger("test-web"))))
    await client.start_server()
    return client


def test_off_loopback_every_request_and_socket_needs_the_token(caplog: pytest.LogCaptureFixture) -> None:
    async def check() -> None:
        client = await _client(FakeSource(), TOKEN)
        try:
            for path in ("/", "/static/app.js", "/api/state", "/ws", f"/?token={'x' * 32}"):
                assert (await client.get(path)).status == 403, path
            page = await client.get(f"/?token={TOKEN}")
            assert page.status == 200 and "<canvas" in await page.text()
            assert (await client.get("/static/app.js")).status == 200, "the page's cookie did not carry the token"
            client.session.cookie_jar.clear()
            assert (await client.get("/api/state", headers={"X-Token": TOKEN})).status == 200
            with pytest.raises(aiohttp.WSServerHandshakeError):
                await client.ws_connect("/ws")
            ws = await client.ws_connect(f"/ws?token={TOKEN}")
            assert (await ws.receive_json())["type"] == "hello"
            await ws.close()
        finally:
            await client.close()

    with caplog.at_level(logging.WARNING, logger="test-web"):
        asyncio.run(check())
    assert any("missing or wrong token" in r.getMessage() for r in caplog.records)


def test_bad_requests_get_a_4xx_and_a_log_line_and_the_socket_lives_on(caplog: pytest.LogCaptureFixture) -> None:
    source = FakeSource()

    async def check() -> None:
        client = await _client(source, None)
        try:
            assert (await client.get("/static/../../etc/passwd")).status == 404
            assert (await client.get("/static/secret.py")).status == 404
            assert (await client.post("/api/state", data=b"x")).status == 405
            with pytest.raises(aiohttp.WSServerHandshakeError):  # another site's page must not drive the car
                await client.ws_connect("/ws", headers={"Origin": "http://evil.example"})
            ws = await client.ws_connect("/ws")
            kinds = set()
            for bad in (
                "not json",
                json.dumps([1, 2]),
                json.dumps({"seq": -1}),
                json.dumps({"seq": 1, "x": 2}),
                json.dumps({"seq": 1, "request": "format c:"}),
                json.dumps({"seq": 1, "pad_axes": [9.0]}),
            ):
                await ws.send_str(bad)
            await ws.send_bytes(b"\x00" * 10)
            await ws.send_str(json.dumps({"seq": 7, "key": "ArrowUp", "down": True}))
            deadline = time.monotonic() + 10
            while not source.inputs and time.monotonic() < deadline:
                msg = await ws.receive(timeout=5)
                kinds.add(msg.type)
            assert [f.seq for f in source.inputs] == [7], "a bad message got through, or the good one did not"
            assert aiohttp.WSMsgType.BINARY in kinds or aiohttp.WSMsgType.TEXT in kinds
            await ws.close()
        finally:
            await client.close()

    with caplog.at_level(logging.WARNING, logger="test-web"):
        asyncio.run(check())
    logged = " ".join(r.getMessage() for r in caplog.records)
    for expected in (
        "404",
        "405",
        "another origin",
        "not a map",
        "< min 0",
        "unknown field",
        "not one of",
        "> max",
        "binary",
    ):
        assert expected in logged, expected
    assert source.connected == 0, "a closed socket stayed connected"


def test_addresses_and_tokens() -> None:
    assert parse_address("") == ("127.0.0.1", 8887)
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("0.0.0.0:8080") == ("0.0.0.0", 8080)
    assert parse_address("[::1]:8887") == ("::1", 8887)
    for bad in ("x", "1.2.3.4:", "host.example:80", "127.0.0.1:70000"):
        with pytest.raises(UserError):
            parse_address(bad)
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and not is_loopback("0.0.0.0")
    assert new_token("127.0.0.1") is None
    token = new_token("0.0.0.0")
    assert token is not None and len(token) >= 24 and token != new_token("0.0.0.0")
    assert page_url(WebParams(host="127.0.0.1", port=8887)) == "http://127.0.0.1:8887/"
    assert page_url(WebParams(host="10.0.0.5", port=80, token=TOKEN)) == f"http://10.0.0.5:80/?token={TOKEN}"


def test_up_refuses_a_taken_web_port_in_one_line(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = run_up(tmp_path, "--duration", "1", "--web", f"127.0.0.1:{port}", timeout=120)
    assert result.returncode == 2
    assert f"web 127.0.0.1:{port}: cannot listen" in result.stderr and "Traceback" not in result.stderr
    bad = run_up(tmp_path, "--duration", "1", "--web", "nonsense:port", timeout=120)
    assert bad.returncode == 2 and "--web nonsense:port" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.stack
def test_replay_plays_a_recorded_run_with_pause_and_seek(tmp_path: Path) -> None:
    run_log = tmp_path / "run.dncrun"
    result = run_up(tmp_path, "--duration", "30", "--strategy", "cv", "--record", str(run_log))
    assert result.returncode == 0, result.stderr[-2000:]
    cycles = json.loads((tmp_path / "r.json").read_text())["cycles"]
    assert cycles > 100, f"the recorded run had only {cycles} cycles (a very loaded machine?)"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    replay = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deepnncar.cli",
            "replay",
            str(run_log),
            "--web",
            f"127.0.0.1:{port}",
            "--duration",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert f"http://127.0.0.1:{port}/" in replay.stdout.readline()
        asyncio.run(_watch_replay(port))
    finally:
        replay.terminate()
        replay.wait(timeout=30)


async def _watch_replay(port: int) -> None:
    async with aiohttp.ClientSession() as session, session.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
        hello = await ws.receive_json(timeout=10)
        assert hello["type"] == "hello" and hello["replay"] is True and hello["track"]["name"] == "track1"
        frames: list[bytes] = []
        seen: list[dict[str, Any]] = []

        async def collect(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                msg = await ws.receive(timeout=5)
                if msg.type == aiohttp.WSMsgType.BINARY:
                    frames.append(msg.data)
                elif msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data)["type"] == "telemetry":
                    seen.append(json.loads(msg.data))

        await collect(2.0)
        assert len(frames) >= 10 and frames[0][:2] == b"\xff\xd8" and len(set(frames)) > 5
        assert seen[-1]["replay_t_s"] > seen[0]["replay_t_s"] and seen[-1]["cycles"] > 0
        duration = seen[-1]["replay_duration_s"]
        assert duration > 5.0
        await ws.send_str(json.dumps({"seq": 1, "request": "pause"}))
        await collect(0.5)
        paused_at = seen[-1]["replay_t_s"]
        await collect(1.0)
        assert seen[-1]["replay_paused"] and seen[-1]["replay_t_s"] == paused_at
        await ws.send_str(json.dumps({"seq": 2, "seek_s": duration - 1.0}))
        await collect(0.5)
        assert abs(seen[-1]["replay_t_s"] - (duration - 1.0)) < 0.01
        cycles_late = seen[-1]["cycles"]
        await ws.send_str(json.dumps({"seq": 3, "seek_s": 1.0}))
        await collect(0.5)
        assert seen[-1]["replay_t_s"] == pytest.approx(1.0) and seen[-1]["cycles"] < cycles_late, "seek back kept"
        assert seen[-1]["car"] is not None, "no world truth in the replay (the track map)"


@pytest.mark.parametrize(
    "content, needle",
    [
        (None, "cannot read"),
        (b"\xc1", "not a deepnncar run log"),
        (b"not msgpack at all", "not a deepnncar-run-log/1 file"),
    ],
)
def test_replay_of_a_bad_file_is_one_line_and_exit_2(tmp_path: Path, content: bytes | None, needle: str) -> None:
    path = tmp_path / "run.dncrun"
    if content is not None:
        path.write_bytes(content)
    result = subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", "replay", str(path)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2 and needle in result.stderr and "Traceback" not in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
