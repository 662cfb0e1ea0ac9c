"""Actors forked from the preloaded zygote (deepnncar/runtime/process_start.py): what spawn gave must still hold.

No leaked processes after a run, a killed actor is forked again, the zygote holds no thread, socket or file an actor
could inherit, and a SIGKILLed supervisor takes the zygote and every actor with it (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import time
from pathlib import Path

import psutil
import pytest
from stack_helpers import record_actuations, run_up, start_up

from deepnncar.config import load_config
from deepnncar.runtime.process_start import COMM_PREFIX, ZYGOTE_COMM, make_starter

pytestmark = pytest.mark.stack

CV_ACTORS = {"world", "gpio", "camera", "opto", "mba", "cv", "dma"}  # `up --strategy cv` on the simulated HAL


def _zygote_of(up_pid: int) -> psutil.Process | None:
    try:
        kids = psutil.Process(up_pid).children()
    except psutil.NoSuchProcess:
        return None
    zygotes = [k for k in kids if k.name() == ZYGOTE_COMM and _alive(k.pid)]
    return zygotes[0] if zygotes else None


def _actors(zygote: psutil.Process) -> dict[str, psutil.Process]:
    out = {}
    for child in zygote.children():
        try:
            name = Path(f"/proc/{child.pid}/comm").read_text().strip()
        except OSError:
            continue
        if name.startswith(COMM_PREFIX) and name != ZYGOTE_COMM:
            out[name.removeprefix(COMM_PREFIX)] = child
    return out


def _wait_for(predicate, timeout_s: float, step_s: float = 0.2):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(step_s)
    return predicate()


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_run_through_the_zygote_leaves_no_process(tmp_path: Path) -> None:
    res = run_up(tmp_path, "--strategy", "cv", "--duration", "6")
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["process_start"]["method"] == "zygote"
    assert report["process_start"]["zygote_launches"] == ["fork"]  # from `up` itself: its libraries shared
    assert set(report["actors"]) == CV_ACTORS
    assert report["cycles"] > 0  # the forked actors ran the cycle
    pids = [p for a in report["actors"].values() for p in a["pids"]] + [report["process_start"]["zygote_pid"]]
    assert [p for p in pids if _alive(p)] == []
    assert list(tmp_path.glob("deepnncar-*")) == []  # the runtime directory is gone too


def test_spawn_is_still_there(tmp_path: Path) -> None:
    """Spawned actors drive: the run is stopped (SIGINT) once the GPIO actor has applied a command, however long
    the cold start took on a loaded machine."""
    up = start_up(tmp_path, "--strategy", "cv", "--duration", "300", "--set", "runtime.process_start=spawn")
    seen: list[tuple[float, dict]] = []
    lock, stop = threading.Lock(), threading.Event()
    watcher = None
    try:
        runtime_dir = _wait_for(lambda: next(tmp_path.glob("deepnncar-*"), None), 60)
        assert runtime_dir is not None, "no runtime directory"
        watcher = threading.Thread(target=record_actuations, args=(runtime_dir, seen, lock, stop), daemon=True)
        watcher.start()
        driving = _wait_for(lambda: any(f.get("reason") == "command" for _t, f in list(seen)), 200)
        assert driving, "the spawned stack never applied a command"
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=60)
    finally:
        stop.set()
        if watcher is not None:
            watcher.join(5)
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["process_start"] == {"method": "spawn", "zygote_pid": None, "zygote_launches": []}
    assert report["cycles"] > 0
    assert [p for a in report["actors"].values() for p in a["pids"] if _alive(p)] == []


def _fd_links(pid: int, skip: set[int] | frozenset[int] = frozenset()) -> list[str]:
    """What a process's descriptors point at. A descriptor closed between the listing and its readlink (a running
    actor opens and closes files) is left out: it was not held."""
    links = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        if int(fd) in skip:
            continue
        with contextlib.suppress(FileNotFoundError):
            links.append(os.readlink(f"/proc/{pid}/fd/{fd}"))
    return links


def test_zygote_inherits_nothing_restarts_and_dies_with_the_supervisor(tmp_path: Path) -> None:
    up = start_up(tmp_path, "--strategy", "cv", "--duration", "120")
    try:
        zygote = _wait_for(lambda: _zygote_of(up.pid), 60)
        assert zygote is not None, "no zygote under the supervisor"
        actors = _wait_for(lambda: (a := _actors(zygote)) and set(a) == CV_ACTORS and a, 90)
        assert actors and set(actors) == CV_ACTORS, f"actors under the zygote: {sorted(_actors(zygote))}"

        # Nothing to inherit: one thread, and no descriptor but stdio, the link to the supervisor and one pidfd
        # per actor (how it waits for them); a forked actor holds none of these.
        assert zygote.num_threads() == 1

        def zygote_links() -> list[str]:
            return sorted(_fd_links(zygote.pid, skip={0, 1, 2}))

        # (the zygote opens an actor's pidfd just after forking it: on a loaded machine, a moment later)
        links = _wait_for(lambda: (x := zygote_links()).count("anon_inode:[pidfd]") == len(actors) and x, 10)
        links = links or zygote_links()
        sockets = [x for x in links if x.startswith("socket:")]
        assert len(sockets) == 1 and links.count("anon_inode:[pidfd]") == len(actors), (links, actors)
        assert len(links) == 1 + len(actors), links
        for actor in actors.values():
            held = _fd_links(actor.pid)
            assert sockets[0] not in held and "anon_inode:[pidfd]" not in held, held

        # `up`'s pre-flight check ran in a child that is gone: the zygote is the supervisor's only child (no
        # multiprocessing resource tracker, no check interpreter left over).
        assert [c.pid for c in psutil.Process(up.pid).children()] == [zygote.pid]

        # Restart: a killed actor is forked again by the zygote.
        old = actors["opto"].pid
        os.kill(old, signal.SIGKILL)
        again = _wait_for(lambda: (a := _actors(zygote).get("opto")) is not None and a.pid != old and a, 60)
        assert again, "the killed opto actor was not restarted"
        assert again.ppid() == zygote.pid

        # PDEATHSIG: kill the supervisor outright; the zygote and every actor must go.
        everyone = [zygote.pid, *(p.pid for p in _actors(zygote).values())]
        os.kill(up.pid, signal.SIGKILL)
        up.wait(30)
        left = _wait_for(lambda: [p for p in everyone if _alive(p)] == [] or None, 30)
        assert left, f"outlived their SIGKILLed supervisor: {[p for p in everyone if _alive(p)]}"
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()


@pytest.mark.parametrize("method", ["zygote", "spawn"])
def test_preflight_check_runs_in_a_child_and_reports_one_line(tmp_path: Path, method: str) -> None:
    """`up`'s check of the run's files, through either process start: a good run's files pass, a missing Q-table is
    its one line; the zygote forks the check (a child of its own) and, after it, has no child left."""
    good = load_config(overrides={"run.strategy": "dw"})
    missing = tmp_path / "no-such-q.npz"
    bad = load_config(overrides={"run.strategy": "dw", "rl.qtable": str(missing)})
    starter = make_starter(method, ["deepnncar.actors.rl"])
    starter.start_service()
    try:
        assert starter.check(good.model_dump_json()) is None
        problem = starter.check(bad.model_dump_json())
        assert problem is not None and str(missing) in problem and "\n" not in problem, problem
        if method == "zygote":
            assert starter.pid is not None
            assert _wait_for(lambda: psutil.Process(starter.pid).children() == [] or None, 10), "check child left"
    finally:
        starter.close()
    if starter.pid is not None:
        assert not _alive(starter.pid)


def test_zygote_refuses_an_unknown_entry() -> None:
    """A fork request names what the child runs from a fixed table (an actor or the pre-flight check), nothing else;
    a bad request is answered with an error and the zygote goes on serving."""
    starter = make_starter("zygote")
    starter.start_service()
    try:
        with pytest.raises(OSError, match="no entry 'os'"):
            starter._fork("os", ["x"], "x")  # type: ignore[attr-defined]
        assert starter.check(load_config().model_dump_json()) is None  # still serving
    finally:
        starter.close()


def test_run_stats_time_the_late_cycles_and_the_supervisors_late_wakes() -> None:
    """The report says when cycles were late (a missed tick, a missed reply, skipped frames) and when the supervisor
    woke late, so a run's misses can be set against machine-wide stalls."""
    from deepnncar.messages import Trace
    from deepnncar.runtime.run_stats import RunStats

    def trace(label: int, t: float, frame_id: int, missed: list[str] | None = None) -> Trace:
        return Trace(
            label=label, t_tick=t, t_sample=t + 0.001, t_sent=t + 0.004, w_lec=0.5, w_cv=0.5, steering_duty=15.0,
            throttle_duty=15.5, speed_mps=0.3, source="dw", missed=missed or [], frame_id=frame_id, t_capture=t,
        )  # fmt: skip

    stats = RunStats(hal="sim")
    for msg in (trace(1, 10.0, 1), trace(2, 10.033, 2), trace(4, 10.3, 9), trace(5, 10.333, 10, ["lec"])):
        stats.on_message(msg, 0.0)
    stats.on_supervisor_gap(10.4, 0.1)  # on time
    stats.on_supervisor_gap(10.9, 0.5)
    report = stats.report(1.0)
    assert report["missed_deadlines"] == 2 and report["frames_skipped"] == 6
    late = [(c["t"], c["kind"], c["n"]) for c in report["late_cycles"]]
    assert late == [(10.3, "tick", 1), (10.3, "skip", 6), (10.333, "reply", 1)]
    assert report["late_cycles"][0]["period_ms"] == 267.0 and report["late_cycles"][2]["missed"] == ["lec"]
    assert report["supervisor_late_wakes"] == [(10.9, 0.5)]


def test_gc_watch_logs_long_pauses_and_its_totals(caplog: pytest.LogCaptureFixture) -> None:
    import gc
    import logging

    from deepnncar.runtime.gc_watch import GcWatch

    log = logging.getLogger("test.gc_watch")
    watch = GcWatch(log, long_pause_s=0.0)  # every pause is "long" here
    with caplog.at_level(logging.INFO, logger="test.gc_watch"):
        gc.collect()
        watch.close()
    assert watch.count[2] >= 1
    assert any("gc: generation 2 paused" in r.message for r in caplog.records)
    assert any("collections (gen 0/1/2)" in r.message for r in caplog.records)
    assert watch._callback not in gc.callbacks


def test_a_killed_zygote_is_started_again_as_a_fresh_interpreter(tmp_path: Path) -> None:
    """The first zygote is forked from `up`; once the supervisor's bus runs threads, a zygote that died is started
    again by exec, and its actors come back under it."""
    up = start_up(tmp_path, "--strategy", "cv", "--duration", "300")
    try:
        first = _wait_for(lambda: _zygote_of(up.pid), 60)
        assert first is not None, "no zygote under the supervisor"
        assert _wait_for(lambda: set(_actors(first)) == CV_ACTORS, 90), sorted(_actors(first))
        os.kill(first.pid, signal.SIGKILL)  # its actors get SIGTERM (PR_SET_PDEATHSIG) and are restarted
        second = _wait_for(lambda: (z := _zygote_of(up.pid)) is not None and z.pid != first.pid and z, 90)
        assert second, "no new zygote"
        assert second.cmdline()[1:3] == ["-m", "deepnncar.runtime.process_start"]  # exec'd, not forked from up
        assert _wait_for(lambda: set(_actors(second)) == CV_ACTORS, 120), sorted(_actors(second))
        assert second.num_threads() == 1
        assert not psutil.pid_exists(first.pid), "the killed zygote was not reaped"
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=60)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["process_start"]["zygote_launches"] == ["fork", "exec"]
    assert [p for a in report["actors"].values() for p in a["pids"] if _alive(p)] == []
