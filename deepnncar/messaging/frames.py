"""Camera frames in shared memory: a ring of slots that the camera actor writes, only references on the bus.

The camera actor owns one ring file, `frames-RING.ring` in the run's private directory (the directory is 0700, the
file is created 0600 with O_EXCL and O_NOFOLLOW). Frame f goes to slot f % slots; `camera.image` and `mba.sample`
carry (ring, slot, frame_id) and the controllers read the pixels in place (docs/architecture.md, "One frame's
path"). Nothing in the file is ever unpickled: a fixed binary header and raw uint8 pixels.

Torn frames: each slot starts with a sequence word, a seqlock. The writer stores 2f+1 (writing), the pixels, then
2f+2 (frame f complete). A reader of frame f checks that the word is 2f+2 before it reads and again after it is done
with the pixels; any other value means the slot was overwritten meanwhile (the camera lapped the ring), and the
frame counts as skipped. A fence orders the word's stores around the pixels' (x86 keeps store order anyway; ARM,
the Pi's, does not), through libatomic's atomic_thread_fence when the system has it.

A restarted camera makes a new ring (a new random id) and removes the old file; readers that still map it keep a
valid mapping until they move to the new ring. The supervisor removes the directory, ring and all, at the end.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import mmap
import os
import secrets
import stat
import struct
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Protocol

import numpy as np

MAGIC = b"DNCRING1"
HEADER = struct.Struct("<8sIIIIQ")  # magic, slots, height, width, channels, slot stride (bytes)
HEADER_BYTES = 64
SLOT_HEADER_BYTES = 64  # the sequence word, padded to a cache line
MAX_SLOTS = 256
PREFIX, SUFFIX = "frames-", ".ring"


class FrameRef(Protocol):
    """What locates a frame: the `frame` and `sample` messages both carry it."""

    ring: int
    slot: int
    frame_id: int


def _load_fence() -> Callable[[], None]:
    """A full memory barrier (C11 atomic_thread_fence(memory_order_seq_cst)), or a no-op where libatomic is absent."""
    name = ctypes.util.find_library("atomic")
    try:
        fn = ctypes.CDLL(name or "libatomic.so.1").atomic_thread_fence
    except (OSError, AttributeError):
        return lambda: None
    fn.argtypes, fn.restype = [ctypes.c_int], None
    seq_cst = ctypes.c_int(5)
    return lambda: fn(seq_cst)


fence = _load_fence()


def ring_path(runtime_dir: Path, ring: int) -> Path:
    """The ring's file; `ring` is an int from a validated message, so a peer cannot name another path."""
    return Path(runtime_dir) / f"{PREFIX}{int(ring):08x}{SUFFIX}"


def _stride(shape: tuple[int, int, int]) -> int:
    return SLOT_HEADER_BYTES + -(-int(np.prod(shape)) // 64) * 64


class _Mapped:
    """One mapped ring: the sequence words and the slots' pixels as numpy views of the mapping."""

    def __init__(self, mm: mmap.mmap, slots: int, shape: tuple[int, int, int], stride: int, writable: bool) -> None:
        self.mm = mm
        self.slots = slots
        self.shape = shape
        buf = memoryview(mm) if writable else memoryview(mm).toreadonly()
        self.seqs = np.ndarray((slots,), "<u8", buf, HEADER_BYTES, (stride,))
        self.images = [
            np.ndarray(shape, np.uint8, buf, HEADER_BYTES + i * stride + SLOT_HEADER_BYTES) for i in range(slots)
        ]

    def release(self) -> None:
        """Drop our views; the mapping is unmapped when the last view of it goes. Never mmap.close() here: numpy
        keeps the mmap itself as a view's base without holding a buffer export, so closing it would unmap memory that
        a caller's frame still points into."""
        self.seqs = np.zeros(0, "<u8")
        self.images = []
        del self.mm


class FrameRing:
    """The writer's side (the camera actor): `write(frame_id, image)` returns the slot; `close()` removes the file."""

    def __init__(self, runtime_dir: Path, shape: tuple[int, int, int], slots: int) -> None:
        if not 1 <= slots <= MAX_SLOTS:
            raise ValueError(f"frame ring: {slots} slots, expected 1..{MAX_SLOTS}")
        self.runtime_dir = Path(runtime_dir)
        self.shape = shape
        self.slots = slots
        remove_rings(self.runtime_dir)  # a crashed camera's ring: its readers keep their mapping until they move on
        stride = _stride(shape)
        size = HEADER_BYTES + slots * stride
        while True:
            self.ring_id = secrets.randbits(32)
            self.path = ring_path(self.runtime_dir, self.ring_id)
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
            except FileExistsError:
                continue
            break
        try:
            os.ftruncate(fd, size)
            mm = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        except BaseException:
            os.close(fd)
            self.path.unlink(missing_ok=True)
            raise
        os.close(fd)
        mm[: HEADER.size] = HEADER.pack(MAGIC, slots, *shape, stride)
        self._ring = _Mapped(mm, slots, shape, stride, writable=True)

    def write(self, frame_id: int, image: np.ndarray) -> int:
        """Copy frame `frame_id` into its slot (seqlock: odd while writing); raises ValueError on a wrong shape."""
        if image.shape != self.shape or image.dtype != np.uint8:
            raise ValueError(f"frame ring: frame {image.shape} {image.dtype}, ring holds {self.shape} uint8")
        slot = frame_id % self.slots
        ring = self._ring
        ring.seqs[slot] = 2 * frame_id + 1
        fence()
        np.copyto(ring.images[slot], image)
        fence()
        ring.seqs[slot] = 2 * frame_id + 2
        return slot

    def close(self) -> None:
        self.path.unlink(missing_ok=True)
        self._ring.release()


def remove_rings(runtime_dir: Path) -> None:
    for path in Path(runtime_dir).glob(f"{PREFIX}*{SUFFIX}"):
        path.unlink(missing_ok=True)


def _open_ring(path: Path, dims: Mapping[str, int]) -> _Mapped | None:
    """Map a ring read-only after checking it is ours: a regular file of our uid, 0600, with a sane header."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or stat.S_IMODE(st.st_mode) & 0o077:
            return None
        if st.st_size < HEADER_BYTES:
            return None
        mm = mmap.mmap(fd, st.st_size, mmap.MAP_SHARED, mmap.PROT_READ)
    except OSError:
        return None
    finally:
        os.close(fd)
    magic, slots, height, width, channels, stride = HEADER.unpack_from(mm, 0)
    shape = (height, width, channels)
    want = (dims.get("camera_height", height), dims.get("camera_width", width), 3)
    ok = (
        magic == MAGIC
        and 1 <= slots <= MAX_SLOTS
        and shape == want
        and stride == _stride(shape)
        and st.st_size == HEADER_BYTES + slots * stride
    )
    if not ok:
        mm.close()
        return None
    return _Mapped(mm, slots, shape, stride, writable=False)


class FrameReader:
    """A reader's side (message buffer's peers: the controllers, the link, the web, the recorder).

    `view(ref)` is the frame's pixels in place (read-only) or None when the slot no longer holds it; after using
    them, `intact(ref)` says whether they stayed that frame throughout. `copy(ref)` does both for a keeper.
    `skipped` counts the frames that were gone or overwritten.
    """

    def __init__(self, runtime_dir: Path, dims: Mapping[str, int] | None = None) -> None:
        self.runtime_dir = Path(runtime_dir)
        self.dims = dict(dims or {})
        self._ring_id: int | None = None
        self._ring: _Mapped | None = None
        self.skipped = 0

    def _mapped(self, ring_id: int) -> _Mapped | None:
        if ring_id != self._ring_id or self._ring is None:
            if self._ring is not None:
                self._ring.release()
            self._ring_id, self._ring = ring_id, _open_ring(ring_path(self.runtime_dir, ring_id), self.dims)
        return self._ring

    def _holds(self, ring: _Mapped, ref: FrameRef) -> bool:
        return int(ring.seqs[ref.slot]) == 2 * ref.frame_id + 2

    def view(self, ref: FrameRef) -> np.ndarray | None:
        ring = self._mapped(ref.ring)
        if ring is None or ref.slot != ref.frame_id % ring.slots or not self._holds(ring, ref):
            self.skipped += 1
            return None
        fence()  # the pixels are read after the word says the slot is complete
        return ring.images[ref.slot]

    def intact(self, ref: FrameRef) -> bool:
        fence()  # ... and the word is read again after the pixels
        ring = self._ring if ref.ring == self._ring_id else None
        if ring is None or not self._holds(ring, ref):
            self.skipped += 1
            return False
        return True

    def copy(self, ref: FrameRef) -> np.ndarray | None:
        view = self.view(ref)
        if view is None:
            return None
        out = view.copy()
        return out if self.intact(ref) else None

    def close(self) -> None:
        if self._ring is not None:
            self._ring.release()
        self._ring_id, self._ring = None, None
