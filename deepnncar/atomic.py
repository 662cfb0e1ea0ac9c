"""Crash-safe writes: a reader sees the old file or the whole new one, never half of one (docs/reliability.md)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: Path, mode: int = 0o644, durable: bool = True) -> Iterator[Path]:
    """A temp file beside `path` (same folder, so the rename is atomic; same suffix, for writers that pick the format
    by it) for the caller to write. On a clean exit it is fsynced and replaces `path`, then the folder is fsynced; on
    an error it goes and `path` stays as it was. `mode` holds from the first byte (mkstemp makes the file 0600)."""
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    tmp = Path(name)
    try:
        os.fchmod(fd, mode)
        os.close(fd)
        yield tmp
        if durable:
            fsync_path(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    if durable:
        fsync_path(path.parent)


def atomic_write(path: Path, data: bytes | str, mode: int = 0o644, durable: bool = True) -> None:
    with atomic_path(path, mode, durable) as tmp:
        tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
