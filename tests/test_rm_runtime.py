"""The resource manager at run time, off-car on loopback: keys, CurveZMQ refusal, fog selection by ping, task
offload and return with the agent state, failover to the local RL actor, and nu_MAX = d_S / T_R."""

from __future__ import annotations

import contextlib
import logging
import os
import select
import socket
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from wire import make

from deepnncar.actors.rm import FogPinger
from deepnncar.build import load_agent
from deepnncar.commands.keys import make_keys
from deepnncar.config import Config
from deepnncar.cycle import capped
from deepnncar.decision import Command
from deepnncar.errors import UserError
from deepnncar.lab.delay_proxy import DelayProxy
from deepnncar.messages import RlRequest
from deepnncar.messaging.bus import Bus
from deepnncar.messaging.curve import generate_keypair
from deepnncar.messaging.runtime_dir import create_runtime_dir, remove_runtime_dir
from deepnncar.resources.fog import FogDevice, FogSelector
from deepnncar.resources.fog_link import device_bus, fog_addresses
from deepnncar.resources.handover import export_agent, import_agent
from deepnncar.resources.offload_stats import OffloadStats
from deepnncar.resources.rl_router import RlRouter
from deepnncar.resources.rl_service import RlService
from deepnncar.resources.speed_cap import PipelineTimeWindow, throttle_duty_cap, v_max_mps

LOG = logging.getLogger("test.rm")
WAIT_S = 20.0  # generous: the machine is shared; nothing below asserts on speed


def free_port_pair() -> int:
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        with contextlib.suppress(OSError), socket.socket() as s2:
            s2.bind(("127.0.0.1", port + 1))
            return port
    raise RuntimeError("no free port pair")


class FogProcess:
    """`deepnncar fog` in its own OS process on loopback."""

    def __init__(self, keys: Path) -> None:
        self.port = free_port_pair()
        self.address = f"tcp://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-m", "deepnncar.cli", "fog", "--listen", self.address, "--keys", str(keys)]
        self.popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        ready, _, _ = select.select([self.popen.stdout], [], [], WAIT_S)
        line = self.popen.stdout.readline() if ready else ""
        assert "serving RL" in line, f"fog process did not start: {line!r}"
        self.pid = int(line.split("pid ")[1].split()[0])

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait()


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("keys")
    make_keys(out, ["fog"])
    return out


@pytest.fixture()
def fog(keys: Path) -> Iterator[FogProcess]:
    proc = FogProcess(keys)
    yield proc
    proc.kill()


@pytest.fixture()
def runtime_dir() -> Iterator[Path]:
    path = create_runtime_dir()
    yield path
    remove_runtime_dir(path)


def make_cfg(keys: Path, devices: list[dict[str, str]]) -> Config:
    return Config.model_validate(
        {
            "rm": {
                "enabled": True,
                "keys_dir": str(keys),
                "fog_devices": devices,
                "fog_rl_deadline_s": 1.0,
                "handover_deadline_s": 5.0,
                "fog_ping_timeout_s": 2.0,
            },
            "runtime": {"rl_deadline_s": 2.0},
        }
    )


class LocalRl:
    """The local RL actor's service (rl.decide + rl.control) in a thread with its own Bus."""

    def __init__(self, cfg: Config, runtime_dir: Path) -> None:
        self.cfg, self.runtime_dir = cfg, runtime_dir
        self.stop = threading.Event()
        self.ready = threading.Event()
        self.pid = os.getpid()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.ready.wait(WAIT_S)

    def _run(self) -> None:
        service = RlService(load_agent(self.cfg), self.pid, active=True, serve_inactive=True)
        with Bus(self.runtime_dir, "rl") as bus:
            decide, control = bus.replier("rl.decide"), bus.replier("rl.control")
            self.ready.set()
            while not self.stop.is_set():
                for sock in bus.poll([decide, control], 20):
                    msg = sock.recv(0)
                    if msg is None:
                        continue
                    if sock is decide:
                        decide.reply(service.decide(msg))
                    else:
                        control.reply(service.control(msg))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(WAIT_S)


def rl_fields(label: int) -> RlRequest:
    return RlRequest(
        label=label, theta_lec=15.0, theta_cv=15.0, lane_count=2, speed_mps=0.3, t_request=time.monotonic()
    )


def publish_until(router: RlRouter, pub: object, fields: dict[str, object], done: object) -> None:
    """Publish an offload decision until the router acted on it (PUB/SUB joins late)."""
    deadline = time.monotonic() + WAIT_S
    while not done() and time.monotonic() < deadline:
        pub.send(make("offload", {**fields, "t": time.monotonic()}))
        time.sleep(0.05)
        router.between_cycles()
    assert done(), f"router did not follow {fields}"


# ---- keys and authentication -----------------------------------------------------------------------------------
def test_keys_are_private_and_allow_listed(tmp_path: Path) -> None:
    files = make_keys(tmp_path, ["fog"])
    assert stat.S_IMODE((tmp_path / "car.key_secret").stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "fog.key_secret").stat().st_mode) == 0o600
    assert (tmp_path / "clients" / "car.key").read_text() == (tmp_path / "car.key").read_text()
    assert tmp_path / "clients" / "car.key" in files
    with pytest.raises(UserError, match="--force"):
        make_keys(tmp_path, ["fog"])


def test_fog_address_has_two_ports() -> None:
    assert fog_addresses("tcp://127.0.0.1:5570") == ("tcp://127.0.0.1:5570", "tcp://127.0.0.1:5571")
    with pytest.raises(UserError):
        fog_addresses("ipc:///tmp/x")


def test_unauthenticated_peer_is_refused(keys: Path, fog: FogProcess, runtime_dir: Path, tmp_path: Path) -> None:
    device = FogDevice(name="Fog1", address=fog.address)
    stranger = tmp_path / "stranger"
    generate_keypair(stranger, "car")  # a car key the fog's allow-list does not hold
    (stranger / "fog.key").write_text((keys / "fog.key").read_text())
    ping = {"op": "ping", "label": 1, "t_request": time.monotonic()}
    with (
        device_bus(runtime_dir, "good", LOG, device, keys) as good,
        device_bus(runtime_dir, "bad", LOG, device, stranger) as bad,
    ):
        assert good.requester("fog.control").request(make("rl_control", ping), WAIT_S) is not None
        assert bad.requester("fog.control").request(make("rl_control", ping), 1.5) is None
    import zmq  # a plain (no CURVE) client gets nothing either

    ctx = zmq.Context()
    try:
        plain = ctx.socket(zmq.DEALER)
        plain.linger = 0
        plain.connect(fog_addresses(fog.address)[1])
        plain.send_multipart([b"", b"hello"])
        assert plain.poll(1000) == 0
    finally:
        ctx.destroy(linger=0)


# ---- fog selection -----------------------------------------------------------------------------------------------
def test_selection_prefers_the_lower_latency_device(keys: Path, fog: FogProcess, runtime_dir: Path) -> None:
    proxy_port = free_port_pair()
    proxy = DelayProxy(proxy_port, fog.port, delay_s=0.015).start()
    try:
        cfg = make_cfg(
            keys,
            [{"name": "Fog1", "address": f"tcp://127.0.0.1:{proxy_port}"}, {"name": "Fog2", "address": fog.address}],
        )
        pinger = FogPinger(cfg, runtime_dir, LOG)
        selector = FogSelector(list(cfg.rm.fog_devices), ping_period_s=10.0, select_after_s=30.0, window=3)
        latencies: dict[str, list[float]] = {"Fog1": [], "Fog2": []}
        for i in range(4):  # simulated clock: pings at 0, 10, 20, 30 s
            for name in ("Fog1", "Fog2"):
                latency = pinger.ping(name)
                assert latency is not None
                latencies[name].append(latency)
                selector.record_ping(name, latency, 10.0 * i)
        pinger.close()
    finally:
        proxy.stop()
    assert min(latencies["Fog1"]) >= 30.0  # the proxy delays each way by 15 ms
    assert selector.select(30.0) == "Fog2"
    row = selector.table()[-1]
    assert row.selected == "Fog2" and row.averages_ms["Fog1"] > row.averages_ms["Fog2"]


# ---- offload, return, failover ---------------------------------------------------------------------------------
def test_offload_and_return_move_the_agent_state(keys: Path, fog: FogProcess, runtime_dir: Path) -> None:
    cfg = make_cfg(keys, [{"name": "Fog1", "address": fog.address}])
    local = LocalRl(cfg, runtime_dir)
    with Bus(runtime_dir, "rm") as rm_bus, Bus(runtime_dir, "dma") as bus:
        pub = rm_bus.publisher("rm.offload")
        router = RlRouter(bus, cfg, runtime_dir, LOG)
        try:
            pids = [router.request(rl_fields(label)).server_pid for label in range(1, 6)]
            assert pids == [local.pid] * 5
            publish_until(
                router,
                pub,
                {"state": "offloaded", "device": "Fog1", "epoch": 1, "reason": "hot"},
                lambda: router.where == "Fog1",
            )
            reply = router.request(rl_fields(6))
            assert reply.server_pid == fog.pid
            trace = router.trace_fields(reply)
            assert trace["rl_host"] == "Fog1" and "offload to Fog1" in trace["rl_event"]
            assert "5 decisions" in trace["rl_event"]  # the fog took over the agent after 5 local decisions
            for label in (7, 8):
                assert router.request(rl_fields(label)).server_pid == fog.pid
            publish_until(
                router, pub, {"state": "onboard", "epoch": 2, "reason": "cool"}, lambda: router.where == "local"
            )
            reply = router.request(rl_fields(9))
            assert reply.server_pid == local.pid
            assert "return from Fog1" in router.trace_fields(reply)["rl_event"]
            ctl = bus.requester("rl.control")
            state = ctl.request(
                make("rl_control", {"op": "export", "label": 99, "t_request": time.monotonic()}), WAIT_S
            )
            assert state.decisions == 9  # 5 local + 3 on the fog + 1 local: the count moved both ways
        finally:
            router.close()
            local.close()


def test_failover_serves_the_same_cycle_locally(keys: Path, fog: FogProcess, runtime_dir: Path) -> None:
    cfg = make_cfg(keys, [{"name": "Fog1", "address": fog.address}])
    cfg = cfg.model_copy(update={"rm": cfg.rm.model_copy(update={"fog_rl_deadline_s": 0.3})})
    local = LocalRl(cfg, runtime_dir)
    with Bus(runtime_dir, "rm") as rm_bus, Bus(runtime_dir, "dma") as bus:
        pub = rm_bus.publisher("rm.offload")
        router = RlRouter(bus, cfg, runtime_dir, LOG)
        try:
            publish_until(
                router,
                pub,
                {"state": "offloaded", "device": "Fog1", "epoch": 1, "reason": "hot"},
                lambda: router.where == "Fog1",
            )
            assert router.request(rl_fields(1)).server_pid == fog.pid
            router.trace_fields(None)
            fog.kill()
            reply = router.request(rl_fields(2))  # fog misses its deadline: the local actor answers this cycle
            assert reply is not None and reply.server_pid == local.pid
            trace = router.trace_fields(reply)
            assert trace["rl_host"] == "local" and "failover" in trace["rl_event"]
            reply = router.request(rl_fields(3))
            assert reply.server_pid == local.pid and "rl_event" not in router.trace_fields(reply)
            router.between_cycles()  # the RM's old decision (same epoch) does not send it back out
            assert router.where == "local"
        finally:
            router.close()
            local.close()


# ---- state handover (pure) -------------------------------------------------------------------------------------
def test_handover_moves_state_and_checks_the_table() -> None:
    cfg = Config()
    a, b = load_agent(cfg), load_agent(cfg)
    for _ in range(7):
        a.decide(14.0, 20.0, 1)
    state = export_agent(a)
    assert state.q.size == 0  # exploiting: both sides hold the same table, only its digest travels
    import_agent(b, state)
    assert b.state() == a.state()
    b.table.q[0, 0, 0, 0, 0] += 1.0
    with pytest.raises(ValueError, match="digest"):
        import_agent(b, state)
    state = export_agent(a, with_table=True)
    import_agent(b, state)
    assert np.array_equal(b.table.q, a.table.q)


# ---- nu_MAX ------------------------------------------------------------------------------------------------------
def test_vmax_is_safe_distance_over_pipeline_time() -> None:
    assert v_max_mps(0.09, 0.130) == pytest.approx(0.6923, abs=1e-4)  # paper: onboard T_R 130 ms
    assert v_max_mps(0.09, 0.140) == pytest.approx(0.6429, abs=1e-4)  # offloaded 140 ms
    curve = Config().actuation.throttle_curve
    window = PipelineTimeWindow(20, 90.0)
    for t_r in [0.10] * 18 + [0.20, 0.20]:
        window.add(t_r)
    t_r = window.estimate_s()
    assert 0.10 < t_r <= 0.20
    assert window.v_max_mps(0.09) == pytest.approx(0.09 / t_r)
    assert throttle_duty_cap(0.09, 0.3, curve) < throttle_duty_cap(0.09, 0.13, curve)  # longer T_R, lower cap
    cap = throttle_duty_cap(0.09, 0.3, curve)
    cmd = Command(15.0, 15.70, 0.5, 0.5, False, "dw")
    assert capped(cmd, cap).throttle_duty == pytest.approx(cap)


def test_offload_stats_report_who_served_each_cycle() -> None:
    stats = OffloadStats()
    base = {"t_sample": 0.0, "speed_mps": 0.4}
    for label, host, pid, event in [
        (1, "local", 10, None),
        (2, "local", 10, None),
        (3, "Fog1", 20, "offload"),
        (4, "Fog1", 20, None),
        (5, "local", 10, "failover"),
    ]:
        f = {
            **base,
            "label": label,
            "t_tick": float(label),
            "t_sent": label + 0.1,
            "rl_host": host,
            "rl_server_pid": pid,
            "rl_event": event,
            "v_max_mps": 0.6,
            "pipeline_time_s": 0.15,
        }
        stats.on_trace(f)
    report = stats.report()
    assert [(r["host"], r["first_label"], r["last_label"]) for r in report["served_by"]] == [
        ("local", 1, 2),
        ("Fog1", 3, 4),
        ("local", 5, 5),
    ]
    assert [e["event"] for e in report["events"]] == ["offload", "failover"]
    assert report["by_placement"]["offloaded"]["cycles"] == 2
    assert "nu_MAX 0.60 m/s" in stats.status()


def test_rm_reads_link_failures_from_router_events() -> None:
    from deepnncar.actors.rm import link_failed

    assert link_failed("failover: no RL reply from Fog1 in 62 ms; served locally from label 401")
    assert link_failed("offload to Fog1 failed: no answer")
    assert link_failed("return from Fog1 (pid 2 -> 1): cool; failover: no RL reply")
    assert not link_failed("offload to Fog1 (pid 1 -> 2, 630 decisions): resume after failover: 60.5 °C ≥ 39.0 °C")
    assert not link_failed(None)
