"""The private directory (mode 0700) that holds the stack's ipc:// socket files.

Only the owner may connect to the on-car sockets: the directory's mode is the access control for ipc links.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from pathlib import Path

from deepnncar.errors import UserError

# sun_path is 108 bytes on Linux; keep room for the longest endpoint file name ("supervisor.heartbeat.sock").
MAX_RUNTIME_DIR_LEN = 80
CONFIG_FILE = "config.json"


def resolved_config_path(runtime_dir: Path) -> Path:
    """Where the supervisor leaves the run's validated config for its actors."""
    return runtime_dir / CONFIG_FILE


def _default_base() -> Path:
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isdir(xdg) and os.access(xdg, os.W_OK | os.X_OK):
        return Path(xdg)
    return Path(tempfile.gettempdir())


def create_runtime_dir(base: Path | None = None) -> Path:
    """A fresh private directory under `base` (default: $XDG_RUNTIME_DIR, else the temp dir)."""
    base = Path(base) if base is not None else _default_base()
    if not base.is_dir():
        raise UserError(str(base), "runtime directory base does not exist or is not a directory")
    path = Path(tempfile.mkdtemp(prefix="deepnncar-", dir=base))  # mkdtemp creates it 0700 atomically
    os.chmod(path, 0o700)
    if len(str(path)) > MAX_RUNTIME_DIR_LEN:
        shutil.rmtree(path, ignore_errors=True)
        raise UserError(str(path), f"path longer than {MAX_RUNTIME_DIR_LEN} characters: ipc socket paths would not fit")
    return path


def check_runtime_dir(path: Path) -> None:
    """Raise UserError unless `path` is a real directory owned by us with mode exactly 0700."""
    try:
        st = os.lstat(path)
    except OSError as exc:
        raise UserError(str(path), f"runtime directory not accessible ({exc.strerror})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise UserError(str(path), "runtime directory is not a directory (or is a symlink)")
    if st.st_uid != os.getuid():
        raise UserError(str(path), f"runtime directory owned by uid {st.st_uid}, not {os.getuid()}")
    mode = stat.S_IMODE(st.st_mode)
    if mode != 0o700:
        raise UserError(str(path), f"runtime directory mode is {mode:04o}, must be 0700")
    if len(str(path)) > MAX_RUNTIME_DIR_LEN:
        raise UserError(str(path), f"path longer than {MAX_RUNTIME_DIR_LEN} characters: ipc socket paths would not fit")


def remove_runtime_dir(path: Path) -> None:
    """Delete the directory and its socket files; a missing directory is fine."""
    path = Path(path)
    if path.is_symlink():
        path.unlink()  # never follow a link into someone else's tree
        return
    shutil.rmtree(path, ignore_errors=True)
