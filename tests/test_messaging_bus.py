"""Bus between real OS processes (multiprocessing spawn): pub/sub, latest-only, Lazy Pirate req/rep, garbage."""

from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zmq
from wire import make

from deepnncar.errors import BadMessage, UserError
from deepnncar.messaging import codec, registry
from deepnncar.messaging.bus import IPC_RECONNECT_MAX_MS, IPC_RECONNECT_MS, Bus
from deepnncar.messaging.runtime_dir import (
    check_runtime_dir,
    create_runtime_dir,
    remove_runtime_dir,
    sweep_stale_runtime_dirs,
)

SPAWN = multiprocessing.get_context("spawn")
CHILD_TIMEOUT_S = 30.0  # generous upper bounds so a broken test fails instead of hanging; never asserted on


@pytest.fixture
def runtime_dir() -> Iterator[Path]:
    path = create_runtime_dir()
    yield path
    remove_runtime_dir(path)


def _cv_fields(label: int) -> dict[str, Any]:
    return {
        "label": label,
        "theta_cv": 15.0,
        "lane_count": 2,
        "segment": "straight",
        "stop": False,
        "t_done": time.monotonic(),
    }


def _steer(label: int) -> dict[str, Any]:
    return {"label": label, "t_request": time.monotonic(), "ring": 0, "slot": 0, "frame_id": label}


def _join(proc: Any) -> None:
    proc.join(CHILD_TIMEOUT_S)
    if proc.is_alive():
        proc.kill()
        proc.join()
    assert proc.exitcode == 0


# -- child processes (top level so spawn can import them) --------------------------------------------------------
def _image_publisher(runtime_dir: Path, ready: Any, burst_done: Any, stop: Any) -> None:
    with Bus(runtime_dir, "test-camera") as bus:
        pub = bus.publisher("world.camera", hwm=64)
        blank = np.zeros((240, 320, 3), np.uint8)
        give_up = time.monotonic() + CHILD_TIMEOUT_S
        while not ready.is_set() and time.monotonic() < give_up:  # slow joiner: until the subscriber hears us
            pub.send(make("image", {"frame_id": 0, "t_capture": time.monotonic()}, {"image": blank}))
            time.sleep(0.01)
        for i in range(1, 21):
            pub.send(make("image", {"frame_id": i, "t_capture": time.monotonic()}, {"image": np.full_like(blank, i)}))
        burst_done.set()
        stop.wait(CHILD_TIMEOUT_S)


def _cv_server(runtime_dir: Path, results: Any) -> None:
    """Replies to cv.steer; silent for label 1, mislabels label 3, stops after label 99."""
    with Bus(runtime_dir, "test-cv") as bus:
        rep = bus.replier("cv.steer")
        give_up = time.monotonic() + CHILD_TIMEOUT_S
        while time.monotonic() < give_up:
            msg = rep.recv(200)
            if msg is None:
                continue
            label = msg.label
            if label == 1:
                time.sleep(0.8)  # longer than the requester's deadline; next recv() answers it with `error`
                continue
            rep.reply(make("cv_reply", _cv_fields(label + 1000 if label == 3 else label)))
            if label == 99:
                break
        results.put(
            {"rejected": bus.rejected.total(), "handled": bus.handled.total(), "unanswered": bus.unanswered.total()}
        )


def _two_servers(runtime_dir: Path) -> None:
    """cv.steer always answers; lec.steer is silent on odd labels; both stop after label 99."""
    with Bus(runtime_dir, "test-controllers") as bus:
        cv, lec = bus.replier("cv.steer"), bus.replier("lec.steer")
        done: set[str] = set()
        give_up = time.monotonic() + CHILD_TIMEOUT_S
        while done != {"cv", "lec"} and time.monotonic() < give_up:
            for rep in bus.poll([cv, lec], 100):
                msg = rep.recv(0)
                if msg is None:
                    continue
                label = msg.label
                if rep is cv:
                    rep.reply(make("cv_reply", _cv_fields(label)))
                elif label % 2 == 0 or label == 99:
                    rep.reply(make("lec_reply", {"label": label, "theta_lec": 12.0, "t_done": time.monotonic()}))
                if label == 99:
                    done.add("cv" if rep is cv else "lec")


def _garbage_sender(runtime_dir: Path, received: Any) -> None:
    ctx = zmq.Context()
    raw = ctx.socket(zmq.PUSH)
    raw.linger = 2000
    raw.connect(registry.ipc_address("supervisor.heartbeat", runtime_dir))
    good = {"name": "test-raw", "pid": os.getpid(), "t": time.monotonic(), "rejected": 0, "handled": 0}
    header = msgpack.packb({"t": "heartbeat", "v": 1, "f": good, "a": []})
    raw.send(b"\xc1 not msgpack")
    raw.send_multipart([header, b"an extra frame"])
    raw.send_multipart(codec.encode(make("speed", {"speed_mps": 1.0, "t_measured": 1.0})))  # wrong type for endpoint
    raw.send(msgpack.packb({"t": "heartbeat", "v": 1, "f": dict(good, rejected=-1), "a": []}))
    raw.send(np.random.default_rng(7).bytes(1000))
    raw.send_multipart(codec.encode(make("heartbeat", good)))  # after all the garbage, on the same pipe: in order
    raw.close()
    ctx.term()
    with Bus(runtime_dir, "test-pusher") as bus:
        assert bus.pusher("supervisor.heartbeat").send(make("heartbeat", dict(good, name="test-bus")))
        received.wait(CHILD_TIMEOUT_S)  # LINGER is 0 on the bus: closing before the pull has it would drop it


# -- tests ---------------------------------------------------------------------------------------------------------
def test_pub_sub_and_latest_only_between_processes(runtime_dir: Path) -> None:
    ready, burst_done, stop = SPAWN.Event(), SPAWN.Event(), SPAWN.Event()
    with Bus(runtime_dir, "test-sub") as bus:
        sub = bus.subscriber("world.camera", hwm=64)
        proc = SPAWN.Process(target=_image_publisher, args=(runtime_dir, ready, burst_done, stop))
        proc.start()
        try:
            first = sub.recv(CHILD_TIMEOUT_S * 1000)
            assert first is not None and first.type == "image"
            assert first.image.shape == (240, 320, 3)
            ready.set()
            assert burst_done.wait(CHILD_TIMEOUT_S)
            time.sleep(0.3)  # let the burst land in our queue, so draining has something to skip
            seen: list[int] = []
            while not seen or seen[-1] != 20:
                msg = sub.recv_latest(CHILD_TIMEOUT_S * 1000)
                assert msg is not None
                seen.append(msg.frame_id)
            assert seen == sorted(set(seen))
            assert len(seen) < 20  # latest-only: the drain skipped older frames
            assert bus.superseded["world.camera"] >= 1
            assert int(msg.image.min()) == 20 and int(msg.image.max()) == 20
            assert sub.recv(0) is None  # drained: nothing left behind
            assert bus.rejected.total() == 0
        finally:
            stop.set()
            _join(proc)


def test_lazy_pirate_request_reply_between_processes(runtime_dir: Path) -> None:
    results = SPAWN.Queue()
    proc = SPAWN.Process(target=_cv_server, args=(runtime_dir, results))
    proc.start()
    try:
        with Bus(runtime_dir, "test-dma") as bus:
            req = bus.requester("cv.steer")
            reply = req.request(make("steer_request", _steer(0)), CHILD_TIMEOUT_S)  # covers the child's start-up
            assert reply is not None and reply.type == "cv_reply" and reply.label == 0

            before = req.socket
            t0 = time.monotonic()
            assert req.request(make("steer_request", _steer(1)), 0.3) is None  # server stays silent
            elapsed = time.monotonic() - t0
            assert 0.3 <= elapsed < 0.3 + 2.0  # returns at the deadline (upper bound only guards against a hang)
            assert bus.misses["cv.steer"] == 1
            assert req.socket is not before and before.closed  # Lazy Pirate: the socket was recreated

            reply = req.request(make("steer_request", _steer(2)), CHILD_TIMEOUT_S)  # the reset socket works again
            assert reply is not None and reply.label == 2

            assert req.request(make("steer_request", _steer(3)), 0.5) is None  # mislabelled reply discarded
            assert bus.stale["cv.steer"] == 1 and bus.misses["cv.steer"] == 2

            # Garbage from a raw REQ: the server answers `error` and stays usable.
            raw = bus.context.socket(zmq.REQ)
            raw.linger = 0
            raw.connect(registry.ipc_address("cv.steer", runtime_dir))
            for junk in ([b"garbage"], codec.encode(make("speed", {"speed_mps": 1.0, "t_measured": 1.0}))):
                raw.send_multipart(junk)
                assert raw.poll(CHILD_TIMEOUT_S * 1000)
                err = codec.decode(raw.recv_multipart(), "error")
                assert err.reason.startswith("bad request")
            raw.close()

            reply = req.request(make("steer_request", _steer(4)), CHILD_TIMEOUT_S)
            assert reply is not None and reply.label == 4
            reply = req.request(make("steer_request", _steer(99)), CHILD_TIMEOUT_S)
            assert reply is not None and reply.label == 99
            assert bus.rejected.total() == 0
        stats = results.get(timeout=CHILD_TIMEOUT_S)
        assert stats["rejected"] == 2
        assert stats["unanswered"] == 1
        assert stats["handled"] == 6  # labels 0, 1, 2, 3, 4, 99
    finally:
        _join(proc)


def test_request_all_waits_for_both_under_one_deadline(runtime_dir: Path) -> None:
    proc = SPAWN.Process(target=_two_servers, args=(runtime_dir,))
    proc.start()
    try:
        with Bus(runtime_dir, "test-dma") as bus:
            cv, lec = bus.requester("cv.steer"), bus.requester("lec.steer")

            def ask(label: int, deadline_s: float) -> list[Any]:
                request = dict(_steer(label), speed_pwm=15.6)
                return bus.request_all(
                    [(cv, make("steer_request", request)), (lec, make("steer_request", request))], deadline_s
                )

            both = ask(0, CHILD_TIMEOUT_S)
            assert [m.type for m in both] == ["cv_reply", "lec_reply"]
            assert [m.label for m in both] == [0, 0]
            cv_only = ask(1, 0.3)
            assert cv_only[0] is not None and cv_only[0].label == 1
            assert cv_only[1] is None
            assert bus.misses == {"lec.steer": 1}
            both = ask(2, CHILD_TIMEOUT_S)
            assert [m.label for m in both if m is not None] == [2, 2]
            assert [m.label for m in ask(99, CHILD_TIMEOUT_S) if m is not None] == [99, 99]
            with pytest.raises(ValueError, match="once"):
                bus.request_all([(cv, make("steer_request", _steer(5))), (cv, make("steer_request", _steer(5)))], 1.0)
            with pytest.raises(BadMessage):
                bus.request_all(
                    [(cv, make("steer_request", _steer(5))), (lec, make("steer_request", dict(_steer(5), label=-1)))],
                    1.0,
                )
    finally:
        _join(proc)


def test_garbage_on_live_socket_is_counted_and_dropped(runtime_dir: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    with Bus(runtime_dir, "test-supervisor") as bus:
        pull = bus.puller("supervisor.heartbeat")
        received = SPAWN.Event()
        proc = SPAWN.Process(target=_garbage_sender, args=(runtime_dir, received))
        proc.start()
        try:
            assert bus.poll([pull], CHILD_TIMEOUT_S * 1000) == [pull]
            first = pull.recv(CHILD_TIMEOUT_S * 1000)
            assert first is not None and first.name == "test-raw"
            assert bus.rejected["supervisor.heartbeat"] == 5
            logged = [r for r in caplog.records if "dropped bad message on supervisor.heartbeat" in r.getMessage()]
            assert len(logged) == 1  # rate-limited: one line for the burst
            second = pull.recv(CHILD_TIMEOUT_S * 1000)
            received.set()
            assert second is not None and second.name == "test-bus"
            assert bus.handled["supervisor.heartbeat"] == 2
        finally:
            received.set()
            _join(proc)


def test_ipc_subscriber_connected_before_the_bind_hears_the_publisher(runtime_dir: Path) -> None:
    """An actor may connect before its peer binds (the RL's cv.out and lec.out at start-up): its ipc connects retry
    within a few ms, not libzmq's default 100 ms, and the link works once the peer is there."""
    with Bus(runtime_dir, "test-sub") as early, Bus(runtime_dir, "test-pub") as late:
        sub = early.subscriber("cv.out")
        assert sub.socket.getsockopt(zmq.RECONNECT_IVL) == IPC_RECONNECT_MS
        assert sub.socket.getsockopt(zmq.RECONNECT_IVL_MAX) == IPC_RECONNECT_MAX_MS
        pub = late.publisher("cv.out")
        assert pub.socket.getsockopt(zmq.RECONNECT_IVL) == 100  # a binding socket keeps libzmq's default
        got, deadline = None, time.monotonic() + CHILD_TIMEOUT_S
        while got is None and time.monotonic() < deadline:  # PUB drops what it sends before the SUB is joined
            assert pub.send(make("cv_reply", _cv_fields(7)))
            got = sub.recv(10)
        assert got is not None and got.label == 7


def test_malformed_reply_resets_requester(runtime_dir: Path) -> None:
    replies = [[b"", b"\xc1junk"], [b"", *codec.encode(make("cv_reply", _cv_fields(1)))]]

    def raw_server(ctx: zmq.Context, bound: threading.Event) -> None:
        rep = ctx.socket(zmq.REP)
        rep.linger = 0
        rep.bind(registry.ipc_address("cv.steer", runtime_dir))
        bound.set()
        for frames in replies:
            if not rep.poll(int(CHILD_TIMEOUT_S * 1000)):
                break
            rep.recv_multipart()
            rep.send_multipart(frames[1:])
        rep.close()

    ctx = zmq.Context()
    bound = threading.Event()
    server = threading.Thread(target=raw_server, args=(ctx, bound))
    server.start()
    try:
        assert bound.wait(CHILD_TIMEOUT_S)
        with Bus(runtime_dir, "test-dma") as bus:
            req = bus.requester("cv.steer")
            assert req.request(make("steer_request", _steer(0)), CHILD_TIMEOUT_S) is None
            assert bus.rejected["cv.steer"] == 1 and bus.misses["cv.steer"] == 1
            reply = req.request(make("steer_request", _steer(1)), CHILD_TIMEOUT_S)
            assert reply is not None and reply.label == 1
    finally:
        server.join(CHILD_TIMEOUT_S)
        ctx.term()


def test_invalid_reply_raises_but_keeps_peer_usable(runtime_dir: Path) -> None:
    outcome: dict[str, Any] = {}

    with Bus(runtime_dir, "test-lec") as server_bus, Bus(runtime_dir, "test-dma") as client_bus:
        rep = server_bus.replier("lec.steer")
        req = client_bus.requester("lec.steer")

        def serve() -> None:
            msg = rep.recv(CHILD_TIMEOUT_S * 1000)
            assert msg is not None
            try:
                rep.reply(make("lec_reply", {"label": msg.label, "theta_lec": float("nan"), "t_done": 1.0}))
            except BadMessage as exc:
                outcome["raised"] = str(exc)
            msg = rep.recv(CHILD_TIMEOUT_S * 1000)
            assert msg is not None
            rep.reply_error("no sample for this label")
            msg = rep.recv(CHILD_TIMEOUT_S * 1000)
            assert msg is not None
            rep.reply(make("lec_reply", {"label": msg.label, "theta_lec": 15.0, "t_done": 1.0}))

        thread = threading.Thread(target=serve)
        thread.start()
        assert req.request(make("steer_request", _steer(5)), CHILD_TIMEOUT_S) is None  # got `error`, not a NaN
        t0 = time.monotonic()
        assert req.request(make("steer_request", _steer(55)), CHILD_TIMEOUT_S) is None  # reply_error: a miss at once
        assert time.monotonic() - t0 < CHILD_TIMEOUT_S / 2
        assert client_bus.misses["lec.steer"] == 2
        reply = req.request(make("steer_request", _steer(6)), CHILD_TIMEOUT_S)
        thread.join(CHILD_TIMEOUT_S)
        assert reply is not None and reply.theta_lec == 15.0
        assert "not finite" in outcome["raised"]
        with pytest.raises(RuntimeError, match="without a pending request"):
            rep.reply(make("lec_reply", {"label": 6, "theta_lec": 15.0, "t_done": 1.0}))


def test_send_validates_and_patterns_are_checked(runtime_dir: Path) -> None:
    with Bus(runtime_dir, "test-gpio") as bus:
        pub = bus.publisher("gpio.command")
        bad = {
            "label": 1,
            "steering_duty": float("nan"),
            "throttle_duty": 15.6,
            "stop": False,
            "w_lec": 0.5,
            "w_cv": 0.5,
            "source": "dma",
            "t_tick": 1.0,
            "t_sent": 1.0,
        }
        with pytest.raises(BadMessage, match="not finite"):
            pub.send(make("command", bad))
        with pytest.raises(BadMessage, match="carries"):
            pub.send(make("speed", {"speed_mps": 1.0, "t_measured": 1.0}))
        with pytest.raises(ValueError, match="not 'rep'"):
            bus.requester("gpio.command")
        with pytest.raises(KeyError, match="no endpoint"):
            bus.subscriber("nope")
        assert pub.send(make("command", dict(bad, steering_duty=15.0)))  # no subscriber: PUB drops, never blocks
    bus.close()  # idempotent


def test_close_does_not_hang_with_queued_messages(runtime_dir: Path) -> None:
    bus = Bus(runtime_dir, "test-hb")
    push = bus.pusher("supervisor.heartbeat")  # nobody binds the puller: messages stay queued
    for i in range(10):
        push.send(make("heartbeat", {"name": "x", "pid": 1, "t": float(i), "rejected": 0, "handled": 0}))
    bus.close()
    with pytest.raises(RuntimeError, match="closed"):
        bus.publisher("rm.vmax")


def test_runtime_dir_is_private(runtime_dir: Path) -> None:
    st = os.lstat(runtime_dir)
    assert stat.S_IMODE(st.st_mode) == 0o700
    assert st.st_uid == os.getuid()
    check_runtime_dir(runtime_dir)
    os.chmod(runtime_dir, 0o755)
    with pytest.raises(UserError, match="0755"):
        check_runtime_dir(runtime_dir)
    with pytest.raises(UserError, match="must be 0700"):
        Bus(runtime_dir, "test")
    os.chmod(runtime_dir, 0o700)


def test_runtime_dir_refuses_symlink_and_missing(runtime_dir: Path, tmp_path: Path) -> None:
    link = tmp_path / "link"
    link.symlink_to(runtime_dir)
    with pytest.raises(UserError, match="symlink"):
        check_runtime_dir(link)
    with pytest.raises(UserError, match="not accessible"):
        check_runtime_dir(tmp_path / "missing")
    remove_runtime_dir(link)
    assert runtime_dir.is_dir() and not link.exists()


def test_remove_runtime_dir(tmp_path: Path) -> None:
    path = create_runtime_dir(tmp_path)
    (path / "x.sock").write_bytes(b"")
    remove_runtime_dir(path)
    assert not path.exists()
    remove_runtime_dir(path)  # already gone: fine


def test_sweep_removes_only_the_dirs_of_killed_runs() -> None:
    """A SIGKILLed run cannot remove its runtime directory; the next run's sweep removes it, and nothing else."""
    tmp_path = Path(tempfile.mkdtemp(prefix="dnc-sw-"))  # ipc paths must stay short
    try:
        _sweep_case(tmp_path)
    finally:
        shutil.rmtree(tmp_path, ignore_errors=True)


def _sweep_case(tmp_path: Path) -> None:
    code = "import sys, time; from deepnncar.messaging.runtime_dir import create_runtime_dir as c; "
    code += "print(c(sys.argv[1]), flush=True); time.sleep(60)"
    child = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    killed = Path(child.stdout.readline().strip())
    (killed / "mba.tick.sock").write_bytes(b"")  # a socket file nobody listens on any more
    child.kill()
    child.wait()
    live = create_runtime_dir(tmp_path)  # this process's: alive
    foreign = tmp_path / "deepnncar-noowner"  # no owner file: not ours to judge
    foreign.mkdir(mode=0o700)
    listening = create_runtime_dir(tmp_path)
    (listening / "owner").write_text(f"{child.pid} -\n")  # names the dead pid, but a socket in it still listens
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(listening / "supervisor.heartbeat.sock"))
    server.listen(1)
    try:
        assert sweep_stale_runtime_dirs(tmp_path) == [killed]
    finally:
        server.close()
    assert not killed.exists() and live.is_dir() and foreign.is_dir() and listening.is_dir()
    assert sweep_stale_runtime_dirs(tmp_path) == [listening]  # its socket closed: now it is stale too
