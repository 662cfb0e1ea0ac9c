"""The private directory (mode 0700) that holds the stack's ipc:// socket files.

Only the owner may connect to the on-car sockets: the directory's mode is the access control for ipc links.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import stat
import tempfile
from pathlib import Path

from deepnncar.errors import UserError

# sun_path is 108 bytes on Linux; keep room for the longest endpoint file name ("supervisor.heartbeat.sock").
MAX_RUNTIME_DIR_LEN = 80
CONFIG_FILE = "config.json"
OWNER_FILE = "owner"  # "PID START" of the process that made the directory (START: /proc/PID/stat's starttime)
PREFIX = "deepnncar-"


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
    path = Path(tempfile.mkdtemp(prefix=PREFIX, dir=base))  # mkdtemp creates it 0700 atomically
    os.chmod(path, 0o700)
    if len(str(path)) > MAX_RUNTIME_DIR_LEN:
        shutil.rmtree(path, ignore_errors=True)
        raise UserError(str(path), f"path longer than {MAX_RUNTIME_DIR_LEN} characters: ipc socket paths would not fit")
    fd = os.open(path / OWNER_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(f"{os.getpid()} {_start_time(os.getpid()) or '-'}\n")
    return path


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (field 22 of /proc/PID/stat): a pid with another start
    time is another process. None when there is no such process."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rfind(")") + 2 :].split()
    return fields[19] if len(fields) > 19 else "-"


def _owner_dead(path: Path) -> bool:
    """True only when the directory's owner file names a process that is gone (or a pid now another process's)."""
    try:
        fd = os.open(path / OWNER_FILE, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False  # no owner file: not ours to judge (another tool, or an older deepnncar)
    with os.fdopen(fd, "rb") as f:
        words = f.read(64).split()
    if len(words) != 2 or not words[0].isdigit():
        return False
    now = _start_time(int(words[0]))
    return now is None or now != words[1].decode(errors="replace")


def _socket_listening(path: Path) -> bool:
    """Whether any ipc socket file in the directory still accepts a connection (a live run, whatever its pid says:
    another pid namespace sharing the directory's base, say)."""
    for sock_path in path.glob("*.sock"):
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe, contextlib.suppress(OSError):
            probe.settimeout(0.2)
            probe.connect(str(sock_path))
            return True
    return False


def sweep_stale_runtime_dirs(base: Path | None = None) -> list[Path]:
    """Remove the runtime directories under `base` that a killed run left behind (a SIGKILLed `up` cannot remove
    its own): ours (owner uid, mode 0700, not a link), their owner process gone, no socket in them listening.
    Returns what was removed."""
    base = Path(base) if base is not None else _default_base()
    removed: list[Path] = []
    for path in sorted(base.glob(f"{PREFIX}*")):
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or stat.S_IMODE(st.st_mode) != 0o700:
            continue
        if _owner_dead(path) and not _socket_listening(path):
            remove_runtime_dir(path)
            removed.append(path)
    return removed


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
