"""The camera's shared-memory frame ring (deepnncar/messaging/frames.py): readers never see a torn frame, a slot
that was reused is a skipped frame, a restarted camera's new ring is followed, the file is private and nothing is
left after a run."""

from __future__ import annotations

import multiprocessing
import os
import signal
import stat
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest
from stack_helpers import record_actuations, start_up, stop_up

from deepnncar.actors.controller import answer
from deepnncar.messages import FrameMsg, SteerRequest
from deepnncar.messaging import frames
from deepnncar.messaging.frames import FrameReader, FrameRing
from deepnncar.messaging.runtime_dir import OWNER_FILE, create_runtime_dir, remove_runtime_dir

SHAPE = (240, 320, 3)
DIMS = {"camera_height": 240, "camera_width": 320}
SPAWN = multiprocessing.get_context("spawn")


@pytest.fixture
def runtime_dir() -> Any:
    path = create_runtime_dir()
    yield path
    remove_runtime_dir(path)


def _frame(value: int) -> np.ndarray:
    return np.full(SHAPE, value % 251, np.uint8)


def _ref(ring: FrameRing, frame_id: int) -> FrameMsg:
    return FrameMsg(ring=ring.ring_id, slot=frame_id % ring.slots, frame_id=frame_id, t_capture=1.0)


def test_a_frame_is_read_in_place_read_only(runtime_dir: Path) -> None:
    ring = FrameRing(runtime_dir, SHAPE, 4)
    reader = FrameReader(runtime_dir, DIMS)
    try:
        image = np.random.default_rng(0).integers(0, 256, SHAPE, dtype=np.uint8)
        ring.write(7, image)
        view = reader.view(_ref(ring, 7))
        assert view is not None and np.array_equal(view, image)
        assert not view.flags.writeable
        with pytest.raises(ValueError):
            view[0, 0, 0] = 1
        assert reader.intact(_ref(ring, 7)) and reader.skipped == 0
        with pytest.raises(ValueError):
            ring.write(8, np.zeros((10, 10, 3), np.uint8))  # the ring holds the camera's size only
    finally:
        reader.close()
        ring.close()


def test_a_reused_slot_is_a_skipped_frame(runtime_dir: Path) -> None:
    ring = FrameRing(runtime_dir, SHAPE, 4)
    reader = FrameReader(runtime_dir, DIMS)
    try:
        ring.write(1, _frame(1))
        ring.write(5, _frame(5))  # slot 1 again: frame 1 is gone before anyone read it
        assert reader.view(_ref(ring, 1)) is None
        assert reader.copy(_ref(ring, 1)) is None
        assert reader.skipped == 2
        assert reader.view(_ref(ring, 2)) is None  # never written
        wrong_slot = FrameMsg(ring=ring.ring_id, slot=2, frame_id=5, t_capture=1.0)
        assert reader.view(wrong_slot) is None
        got = reader.copy(_ref(ring, 5))
        assert got is not None and int(got.min()) == int(got.max()) == 5
    finally:
        reader.close()
        ring.close()


def test_overwritten_while_read_is_never_an_answer(runtime_dir: Path) -> None:
    """The camera laps the ring while the controller computes: the reply is an error, not the torn frame's."""
    ring = FrameRing(runtime_dir, SHAPE, 4)
    reader = FrameReader(runtime_dir, DIMS)
    try:
        ring.write(3, _frame(3))
        request = SteerRequest(label=9, t_request=1.0, ring=ring.ring_id, slot=3, frame_id=3)

        def lapping(image: np.ndarray, _request: SteerRequest) -> Any:
            ring.write(7, _frame(7))  # slot 3 reused mid-computation
            return FrameMsg(ring=0, slot=0, frame_id=int(image[0, 0, 0]), t_capture=1.0)

        reply = answer(reader, request, lapping)
        assert isinstance(reply, str) and "overwritten while read" in reply

        ring.write(11, _frame(11))
        fresh = SteerRequest(label=10, t_request=1.0, ring=ring.ring_id, slot=3, frame_id=11)
        kept = answer(
            reader, fresh, lambda image, _r: FrameMsg(ring=0, slot=0, frame_id=int(image[0, 0, 0]), t_capture=1.0)
        )
        assert isinstance(kept, FrameMsg) and kept.frame_id == 11
    finally:
        reader.close()
        ring.close()


def test_a_slot_being_written_is_not_read(runtime_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Between the writer's two sequence stores (the fences are where it is) a reader must refuse the slot."""
    ring = FrameRing(runtime_dir, SHAPE, 2)
    reader = FrameReader(runtime_dir, DIMS)
    seen: list[Any] = []
    real_fence = frames.fence
    try:
        ring.write(0, _frame(0))

        def spy() -> None:
            if len(seen) < 2:  # the writer's two fences; the reader's own calls come after
                seen.append(reader.view(_ref(ring, 0)) is None and reader.view(_ref(ring, 2)) is None)
            real_fence()

        monkeypatch.setattr(frames, "fence", spy)
        ring.write(2, _frame(2))
        assert seen == [True, True]
    finally:
        reader.close()
        ring.close()


def _lapping_writer(runtime_dir: str, ring_file: Any, frames_n: int, done: Any) -> None:
    ring = FrameRing(Path(runtime_dir), SHAPE, 2)
    ring_file.value = ring.ring_id
    try:
        for f in range(frames_n):
            ring.write(f, _frame(f))
    finally:
        done.set()
        time.sleep(0.5)
        ring.close()


def test_a_writer_lapping_a_reader_in_another_process_never_gives_a_torn_copy(runtime_dir: Path) -> None:
    """Two slots, a writer as fast as it goes: every copy the reader gets is one whole frame (one value throughout),
    the others are counted as skipped."""
    ring_id, done = SPAWN.Value("q", -1), SPAWN.Event()
    proc = SPAWN.Process(target=_lapping_writer, args=(str(runtime_dir), ring_id, 20_000, done))
    proc.start()
    reader = FrameReader(runtime_dir, DIMS)
    try:
        while ring_id.value < 0 and proc.is_alive():
            time.sleep(0.01)
        whole = asked = 0
        while not done.is_set():
            seqs = reader._mapped(ring_id.value).seqs  # the newest complete frame: the one the writer laps next
            # read slot by slot, so both can look mid-write (slot 0 before its end, slot 1 after its start)
            complete = [int(s) for s in seqs if s % 2 == 0]
            newest = max(complete) // 2 - 1 if complete else -1
            if newest < 0:
                continue
            got = reader.copy(FrameMsg(ring=ring_id.value, slot=newest % 2, frame_id=newest, t_capture=1.0))
            asked += 1
            if got is not None:
                assert int(got.min()) == int(got.max()) == newest % 251, f"frame {newest} torn"
                whole += 1
        print(f"{whole} whole copies, {reader.skipped} skipped")
        assert whole + reader.skipped == asked  # every frame asked for was either whole or counted
        assert whole > 0, "the reader never got a frame: nothing was checked"
    finally:
        reader.close()
        proc.join(30)
    assert proc.exitcode == 0


def test_a_new_ring_replaces_the_old_and_readers_follow(runtime_dir: Path) -> None:
    """A restarted camera: its ring is new, the dead camera's file is removed, a reader moves over."""
    old = FrameRing(runtime_dir, SHAPE, 4)
    reader = FrameReader(runtime_dir, DIMS)
    try:
        old.write(0, _frame(0))
        held = reader.view(_ref(old, 0))
        assert held is not None
        new = FrameRing(runtime_dir, SHAPE, 4)  # (the old camera died without closing)
        assert not old.path.exists() and new.path.exists() and new.ring_id != old.ring_id
        new.write(0, _frame(100))
        got = reader.copy(_ref(new, 0))
        assert got is not None and int(got.max()) == 100
        assert int(held.max()) == 0  # a view of the old mapping stays valid while it is held
        assert reader.view(_ref(old, 0)) is None  # ... but the old ring is gone for new reads
        new.close()
        assert [p.name for p in runtime_dir.iterdir()] == [OWNER_FILE]  # no ring file left
    finally:
        reader.close()
        old.close()


def test_the_ring_is_private_and_a_foreign_file_is_refused(runtime_dir: Path) -> None:
    ring = FrameRing(runtime_dir, SHAPE, 4)
    reader = FrameReader(runtime_dir, DIMS)
    try:
        st = os.stat(ring.path)
        assert stat.S_IMODE(st.st_mode) == 0o600 and st.st_uid == os.getuid()
        assert ring.path.parent == runtime_dir and stat.S_IMODE(os.stat(runtime_dir).st_mode) == 0o700
        ring.write(0, _frame(0))
        assert reader.view(_ref(ring, 0)) is not None
        os.chmod(ring.path, 0o644)
        assert FrameReader(runtime_dir, DIMS).view(_ref(ring, 0)) is None  # readable by others: not ours to trust
        os.chmod(ring.path, 0o600)
        assert FrameReader(runtime_dir, {"camera_height": 480, "camera_width": 640}).view(_ref(ring, 0)) is None
        link = frames.ring_path(runtime_dir, 1234)
        link.symlink_to(ring.path)
        assert FrameReader(runtime_dir, DIMS).view(FrameMsg(ring=1234, slot=0, frame_id=0, t_capture=1.0)) is None
        link.unlink()
        bad = frames.ring_path(runtime_dir, 99)
        fd = os.open(bad, os.O_WRONLY | os.O_CREAT, 0o600)
        os.write(fd, b"not a ring" * 100)
        os.close(fd)
        assert FrameReader(runtime_dir, DIMS).view(FrameMsg(ring=99, slot=0, frame_id=0, t_capture=1.0)) is None
    finally:
        reader.close()
        ring.close()


def _rings(folder: Path) -> list[Path]:
    return sorted(folder.glob("deepnncar-*/frames-*.ring"))


def _actor_pid(up_pid: int, name: str) -> int | None:
    try:
        for p in psutil.Process(up_pid).children(recursive=True):
            if Path(f"/proc/{p.pid}/comm").read_text().strip() == f"dnc-{name}":
                return p.pid
    except (psutil.NoSuchProcess, OSError):
        return None
    return None


def _wait_for(predicate: Any, timeout_s: float) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.1)
    return predicate()


@pytest.mark.stack
def test_the_stack_drives_on_shared_frames_across_camera_and_reader_restarts_and_leaves_nothing(tmp_path: Path) -> None:
    up = start_up(tmp_path, "--strategy", "cv", "--duration", "120")
    actuations: list[tuple[float, dict[str, Any]]] = []
    lock, stop = threading.Lock(), threading.Event()
    watcher: threading.Thread | None = None
    try:
        rings = _wait_for(lambda: _rings(tmp_path), 90)
        assert len(rings) == 1, f"one ring in the run's directory, found {rings}"
        assert stat.S_IMODE(os.stat(rings[0]).st_mode) == 0o600
        watcher = threading.Thread(target=record_actuations, args=(rings[0].parent, actuations, lock, stop))
        watcher.start()
        driving = _wait_for(lambda: any(not a["neutral"] for _, a in list(actuations)), 90)
        assert driving, "the stack never drove on the ring's frames"

        camera = _actor_pid(up.pid, "camera")
        assert camera is not None
        os.kill(camera, signal.SIGKILL)  # the writer: a new ring
        replaced = _wait_for(lambda: (r := _rings(tmp_path)) and r != rings and r, 60)
        assert replaced and len(replaced) == 1, f"the restarted camera's ring: {replaced} (before {rings})"
        t_new = time.monotonic()
        again = _wait_for(lambda: any(t > t_new and not a["neutral"] for t, a in list(actuations)), 60)
        assert again, "no driving on the restarted camera's frames"

        cv = _actor_pid(up.pid, "cv")
        assert cv is not None
        os.kill(cv, signal.SIGKILL)  # a reader: its successor maps the ring afresh
        restarted = _wait_for(lambda: (p := _actor_pid(up.pid, "cv")) is not None and p != cv, 60)
        assert restarted, "the killed cv actor was not restarted"
        t_cv = time.monotonic()
        steered = _wait_for(lambda: any(t > t_cv and not a["neutral"] for t, a in list(actuations)), 60)
        assert steered, "no driving after the reader's restart"
        assert _rings(tmp_path) == replaced  # readers never make or remove a ring
    finally:
        stop.set()
        if watcher is not None:
            watcher.join(10)
        stop_up(up)
    assert up.returncode == 0, up.stderr.read() if up.stderr else ""
    assert list(tmp_path.glob("deepnncar-*")) == [], "the runtime directory (and its ring) outlived the run"
    assert list(tmp_path.rglob("*.ring")) == []
