"""The real multi-process stack on the simulated HAL: separate OS processes over ZeroMQ."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import psutil
import pytest
from stack_helpers import run_up, start_up

from deepnncar.runtime.process_start import actor_name

pytestmark = pytest.mark.stack


@pytest.fixture
def tmp_path(short_tmp: Path) -> Path:
    return short_tmp


def up(tmp_path: Path, *args: str, timeout: float = 240) -> tuple[subprocess.CompletedProcess[str], dict]:
    result = run_up(tmp_path, "--mode", "autonomous", *args, timeout=timeout)
    report = tmp_path / "r.json"
    return result, json.loads(report.read_text()) if report.exists() else {}


def alive(pids: list[int]) -> list[int]:
    """The pids that still run (zombies count as gone)."""
    still = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                still.append(pid)
        except psutil.NoSuchProcess:
            continue
    return still


def all_pids(report: dict) -> list[int]:
    return [pid for actor in report["actors"].values() for pid in actor["pids"]]


def test_cv_stack_laps_track1(tmp_path: Path) -> None:
    result, report = up(tmp_path, "--strategy", "cv", "--track", "track1", "--speed", "0.45", "--laps", "1")
    assert result.returncode == 0, result.stderr + (tmp_path / "actors.log").read_text()[-3000:]
    assert report["laps"] >= 1
    pids = {name: a["pid"] for name, a in report["actors"].items()}
    assert set(pids) == {"world", "gpio", "camera", "opto", "mba", "cv", "dma"}
    assert len(set(pids.values())) == len(pids), "every actor is its own process"
    assert os.getpid() not in pids.values()
    assert report["cycles"] > 100
    assert report["cycle_ms"]["p50"] is not None and report["cycle_ms"]["p50"] < 50
    assert all(a["restarts"] == 0 for a in report["actors"].values())
    assert "summary" not in result.stderr
    assert "laps" in result.stdout
    # nothing left behind: no actor processes, no ipc files
    time.sleep(0.5)
    assert alive(all_pids(report)) == []
    assert not list(tmp_path.glob("deepnncar-*"))


def test_another_camera_size_goes_through_every_actor(tmp_path: Path) -> None:
    """The image messages' shape follows the camera config (deepnncar/messages.py, Config.image_dims): with a
    160x120 camera the frames reach the buffer, the lane detector and the LEC, and nothing is rejected."""
    size = ("--set", "sim.render.width=160", "--set", "sim.render.height=120")
    result, report = up(tmp_path, "--strategy", "dw", "--speed", "0.45", "--duration", "15", *size)
    assert result.returncode == 0, result.stderr + (tmp_path / "actors.log").read_text()[-3000:]
    assert report["cycles"] > 50
    sources = report["decision_sources"]
    assert sources.get("stop", 0) < report["cycles"], sources  # it steered, not only stopped
    assert not any(report["rejected_messages"].values()), report["rejected_messages"]


def test_sigterm_shutdown_in_order_with_neutral_throttle(tmp_path: Path) -> None:
    """SIGTERM: the DMA stops first (no more decisions), then GPIO, which goes neutral, then the rest in reverse start
    order, one after the other; the last PWM applied is neutral and nothing drives after it."""
    from deepnncar.lab.faults import StackUnderTest

    stack = StackUnderTest(tmp_path / "term", "cv", duration_s=60)
    try:
        stack.start()
        assert stack.wait_steady(timeout_s=30)
        t_term = time.monotonic()
        data = stack.finish(early=True)  # SIGTERM, the orderly stop
    finally:
        stack.abort()
    assert stack.popen is not None and stack.popen.returncode == 0, stack.stderr[-2000:]
    assert data["cycles"] > 0 and data["duration_s"] < 30
    stopped = [e for e in data["events"] if e["event"] == "stopped"]
    order = [e["actor"] for e in stopped]
    started = list(data["actors"])  # start order
    assert order == ["dma", "gpio", *[a for a in reversed(started) if a not in ("dma", "gpio")]], order
    assert all(e["code"] == 0 for e in stopped), stopped  # each stopped on SIGTERM, none had to be killed
    times = [e["t"] for e in stopped]
    assert times == sorted(times) and times[0] >= t_term
    acts = [m.msg for m in stack.messages if m.type == "actuation"]
    assert any(a.reason == "command" and not a.neutral for a in acts), "it never drove"
    last = acts[-1]
    assert last.reason == "shutdown" and last.neutral, acts[-3:]
    assert (last.steering_duty, last.throttle_duty) == (15.0, 15.0)
    dma_stop, gpio_stop = times[0], times[1]
    assert dma_stop <= last.t_applied <= gpio_stop  # neutral after the decisions ended, before GPIO was gone
    after_dma = [a for a in acts if a.t_applied > dma_stop and not a.neutral]
    assert after_dma == [], "a driving duty was applied after the DMA stopped"
    time.sleep(0.5)
    assert stack.leftovers() == []
    assert not stack.runtime_dir_left()


def loaded_libraries(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return ""


def test_lec_stack_drives_without_torch_in_any_process(tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    proc = start_up(tmp_path, "--strategy", "lec", "--speed", "0.4", "--duration", "25")
    try:
        time.sleep(12)
        stack = psutil.Process(proc.pid)
        processes = [stack, *stack.children(recursive=True)]
        names = [actor_name(p) for p in processes]
        assert "lec" in names, names
        for p in processes:
            maps = loaded_libraries(p.pid)
            assert maps, f"could not read the memory map of {p.pid}"
            assert "torch" not in maps, f"torch is loaded in {p.cmdline()}"
    finally:
        _out, err = proc.communicate(timeout=90)
    assert proc.returncode == 0, err
    data = json.loads(report.read_text())
    assert data["decision_sources"].get("lec", 0) > 0.9 * data["cycles"]
    assert data["mean_speed_mps"] > 0.3 and data["interventions"] == 0


def test_hold_pipeline_time_delays_actuation_to_the_pis_timing(tmp_path: Path) -> None:
    result, report = up(
        tmp_path, "--strategy", "cv", "--track", "track1", "--speed", "0.45", "--laps", "1", "--hold-pipeline-time"
    )
    assert result.returncode == 0, result.stderr + (tmp_path / "actors.log").read_text()[-3000:]
    # frame -> actuation includes the held T_R (the real car's SS log: p50 83.6 ms); without the hold the
    # stack acts within a few ms here
    assert report["laps"] >= 1
    # each command waits for a T_R from the real car's SS log (p50 83.6 ms) counted from the DMA's tick; the frame
    # may arrive up to one frame period (33 ms) after the tick, and it is stamped when the world's render of it is
    # done (actors/world.camera_frame), at most about one more period later. Without the hold the stack acts within
    # a few ms of the frame.
    assert report["frame_to_actuation_ms"]["p50"] >= 83.6 - 2 * 33.4
    # one command acts per held cycle (~10 per second); the DMA's cycles in between are dropped
    assert report["actuations"] <= 0.6 * report["cycles"]
