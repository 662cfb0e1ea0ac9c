"""How the supervisor starts its actor processes: forked from a preloaded zygote (the default) or spawned cold.

Spawning ran one fresh interpreter per actor, each importing numpy, pyzmq, pydantic and OpenCV by itself: ten
cold imports at start-up on the Pi's slow cores, and ten private copies of the same libraries in memory. The zygote
is one interpreter, started by the supervisor, that imports those libraries and the run's actor modules once and
then forks an actor per request. The forked actors share the zygote's pages until they write to them.

What spawn gave and the zygote keeps:
- no inherited sockets or threads: the zygote opens no ZeroMQ context and runs one thread (OpenBLAS is held to one
  thread, so importing numpy starts none; onnxruntime is not preloaded, since importing it starts a thread and opens
  a telemetry database), and a forked actor closes every descriptor but its stdio before it runs;
- PR_SET_PDEATHSIG: the zygote dies with the supervisor and each actor with the zygote, so no actor outlives the
  supervisor (a SIGKILLed supervisor included);
- restart: a restart is one more fork; exit statuses come back from the zygote, which reaps its children, in
  Popen's convention (negative: killed by that signal).

The link to the zygote is a private socketpair: JSON requests, the actor's output pipe passed as a descriptor
(SCM_RIGHTS). Nothing is pickled. Run as `python -m deepnncar.runtime.process_start --fd N --preload a,b` (the
supervisor does).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import importlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Literal, Protocol

import psutil

if TYPE_CHECKING:
    from deepnncar.config import Config

StartMethod = Literal["zygote", "spawn"]

# Imported once in the zygote: what (nearly) every actor imports. onnxruntime is left out on purpose (see above).
PRELOAD_LIBRARIES = (
    "numpy",
    "zmq",
    "msgpack",
    "pydantic",
    "yaml",
    "cv2",
    "numpy.random",
    "deepnncar.config",
    "deepnncar.messaging.bus",
    "deepnncar.actors.__main__",
)
ZYGOTE_MODULE = "deepnncar.runtime.process_start"
COMM_PREFIX = "dnc-"  # an actor's process name (/proc/PID/comm, 15 characters at most): dnc-cv, dnc-lec, ...
ZYGOTE_COMM = f"{COMM_PREFIX}zygote"
MAX_MESSAGE = 1 << 17  # a request carries the config's JSON for the pre-flight check (about 5 kB)
# What a forked child may run, by the name a request gives: an actor, or up's pre-flight check of the run's files.
# Found by module name: the runtime starts them, it does not depend on their code (docs/architecture.md, "Layers").
ENTRIES = {"actor": "deepnncar.actors.__main__", "preflight": "deepnncar.runtime.preflight"}
PREFLIGHT_NAME = "preflight"
READY_TIMEOUT_S = 60.0


class ActorHandle(Protocol):
    """The part of subprocess.Popen the supervisor uses."""

    pid: int
    stdout: IO[bytes] | None
    returncode: int | None

    def poll(self) -> int | None: ...
    def wait(self, timeout: float | None = None) -> int: ...
    def send_signal(self, sig: int) -> None: ...
    def kill(self) -> None: ...


class ProcessStarter(Protocol):
    method: StartMethod
    pid: int | None  # the zygote's pid (None for spawn)
    output: IO[bytes] | None  # the zygote's own output, for the run's log (None for spawn)
    marks: dict[str, float]  # start-up timestamps (CLOCK_MONOTONIC): zygote launched, zygote ready

    def start_service(self) -> None: ...
    def start(self, name: str, runtime_dir: Path) -> ActorHandle: ...
    def check(self, cfg_json: str) -> str | None: ...
    def close(self) -> None: ...


def preflight_result(code: int, output: str) -> str | None:
    """The pre-flight child's verdict: None (exit 0), its one line (exit 2, a user error); anything else is a bug in
    the check, raised with what it printed."""
    from deepnncar.errors import EXIT_USER_ERROR

    lines = [ln for ln in output.splitlines() if ln.strip()]
    if code == 0:
        return None
    if code == EXIT_USER_ERROR and lines:
        return lines[-1]
    raise RuntimeError(f"the pre-flight check of the run's files failed (status {code}): {output.strip()}")


def actor_name(proc: psutil.Process) -> str | None:
    """The actor a process of the stack runs, or None: a forked actor by its process name (dnc-NAME; the zygote,
    forked from `up` itself, shares up's command line), a spawned one by its command line (`-m deepnncar.actors
    NAME`). Raises psutil.Error for a process that is gone."""
    comm = proc.name()
    if comm.startswith(COMM_PREFIX):
        return None if comm == ZYGOTE_COMM else comm.removeprefix(COMM_PREFIX)
    cmd = proc.cmdline()
    if "deepnncar.actors" in cmd and cmd.index("deepnncar.actors") + 1 < len(cmd):
        return cmd[cmd.index("deepnncar.actors") + 1]
    return None


def is_zygote(proc: psutil.Process) -> bool:
    return proc.name() == ZYGOTE_COMM


def _name_self(comm: str) -> None:
    with contextlib.suppress(OSError):  # ps and top show which process is which, not ten times up's command
        Path("/proc/self/comm").write_text(comm[:15])


def _threads() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return 2  # unknown: as if threaded


class _SignalsByPid:
    """send_signal/kill the way Popen does them, for a child this process did not spawn: by pid, while it lives."""

    pid: int

    def poll(self) -> int | None:
        raise NotImplementedError

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkedZygote(_SignalsByPid):
    """The zygote forked from `up` itself (no exec): Popen's poll/wait/terminate/kill on a bare pid."""

    def __init__(self, pid: int, stdout: IO[bytes]) -> None:
        self.pid = pid
        self.stdout: IO[bytes] | None = stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            with contextlib.suppress(ChildProcessError):
                pid, status = os.waitpid(self.pid, os.WNOHANG)
                if pid == self.pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"zygote pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)
        assert self.returncode is not None
        return self.returncode

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)


def actor_argv(name: str, runtime_dir: Path) -> list[str]:
    return [name, "--runtime-dir", str(runtime_dir)]


class SpawnStarter:
    """One fresh interpreter per actor (`python -m deepnncar.actors NAME`)."""

    method: StartMethod = "spawn"
    pid: int | None = None
    output: IO[bytes] | None = None

    def __init__(self) -> None:
        self.marks: dict[str, float] = {}

    def start_service(self) -> None:
        pass

    def start(self, name: str, runtime_dir: Path) -> ActorHandle:
        cmd = [sys.executable, "-m", "deepnncar.actors", *actor_argv(name, runtime_dir)]
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def check(self, cfg_json: str) -> str | None:
        """The run's files checked in a fresh interpreter; the config's JSON on its stdin, not its command line."""
        cmd = [sys.executable, "-m", ENTRIES["preflight"]]
        done = subprocess.run(cmd, input=cfg_json, capture_output=True, text=True, check=False)
        return preflight_result(done.returncode, done.stdout + done.stderr)

    def close(self) -> None:
        pass


class ZygoteChild(_SignalsByPid):
    """An actor forked by the zygote: Popen's poll/wait/kill, with its exit status reported by the zygote."""

    def __init__(self, zygote: ZygoteStarter, pid: int, stdout: IO[bytes]) -> None:
        self._zygote = zygote
        self.pid = pid
        self.stdout: IO[bytes] | None = stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self._zygote.collect(0.0)
            self.returncode = self._zygote.exit_code(self.pid)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(f"actor pid {self.pid}", timeout or 0.0)
            self._zygote.collect(left)
        assert self.returncode is not None
        return self.returncode


class ZygoteStarter:
    """The supervisor's end of the zygote: starts it on first use (and again if it died), asks it for actors."""

    method: StartMethod = "zygote"

    def __init__(self, preload: Iterable[str] = ()) -> None:
        self.preload = tuple(dict.fromkeys((*PRELOAD_LIBRARIES, *preload)))
        self.pid: int | None = None
        self.output: IO[bytes] | None = None  # the zygote's own stdout/stderr (it writes only on failure)
        self._popen: subprocess.Popen[bytes] | ForkedZygote | None = None
        self._sock: socket.socket | None = None
        self._exits: dict[int, int] = {}
        self._live: set[int] = set()
        self._ready = False
        self._ready_reply: dict | None = None
        self.marks: dict[str, float] = {}
        self.launches: list[str] = []  # how each zygote was started: "fork" (from `up`) or "exec"

    def start_service(self) -> None:
        """Launch the zygote now, without waiting: its imports run while the caller goes on (`up` checks the run's
        files meanwhile); the first start() waits for it to be ready."""
        if self._popen is None:
            self._launch()

    def _running(self) -> bool:
        return self._sock is not None and self._popen is not None and self._popen.poll() is None

    def _ensure_running(self) -> socket.socket:
        if not self._running():
            self._launch()
        if not self._ready:
            self._await_ready()
        assert self._sock is not None
        return self._sock

    def _await_ready(self) -> None:
        reply = self._ready_reply or self._request_reply("ready", READY_TIMEOUT_S)
        if not reply.get("ok"):
            raise RuntimeError(f"process start: the zygote failed to preload: {reply.get('error')}")
        self._ready = True
        self.marks.setdefault("zygote_ready_t", float(reply.get("t", time.monotonic())))
        self._ready_reply = None

    def _launch(self, first: tuple[bytes, int] | None = None) -> None:
        """Fork the zygote from this process while it runs one thread (`up`, before the supervisor opens its ZeroMQ
        context): the libraries `up` has loaded (numpy, pydantic, pyzmq, the config) are then shared with the zygote
        and every actor, not loaded a second time. Otherwise (a relaunch, once the supervisor's bus runs threads)
        start it as a fresh interpreter. `first`: a request (and its descriptor) queued on the link before the
        zygote starts, which it serves before its preload."""
        self._lost()
        self._reap_old()
        self._ready = False
        self._ready_reply = None
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        if first is not None:
            socket.send_fds(ours, [first[0]], [first[1]])
        self.marks.setdefault("zygote_launched_t", time.monotonic())
        with theirs:
            forked = _threads() == 1
            self._popen = self._fork_zygote(theirs) if forked else self._exec_zygote(theirs)
        self.launches.append("fork" if forked else "exec")
        self._sock = ours
        self.pid = self._popen.pid
        self.output = self._popen.stdout

    def _reap_old(self) -> None:
        """The zygote this replaces is gone (its link closed) or going: make sure, and reap it (no zombie left)."""
        old, self._popen = self._popen, None
        if old is None:
            return
        if old.poll() is None:
            old.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            old.wait(timeout=5.0)

    def _exec_zygote(self, theirs: socket.socket) -> subprocess.Popen[bytes]:
        env = {**os.environ}
        env.setdefault("OPENBLAS_NUM_THREADS", "1")  # importing numpy then starts no thread in the zygote
        cmd = [sys.executable, "-m", ZYGOTE_MODULE, "--fd", str(theirs.fileno())]
        cmd += ["--preload", ",".join(self.preload)]
        return subprocess.Popen(
            cmd,
            pass_fds=[theirs.fileno()],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
        )

    def _fork_zygote(self, theirs: socket.socket) -> ForkedZygote:
        read_end, write_end = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        parent = os.getpid()
        # What `up` has loaded is shared with the zygote from here on: out of the collector's reach on both sides, so
        # the supervisor's own collections do not copy those pages either (docs/results.md, "Start-up and memory")
        gc.collect()
        gc.freeze()
        pid = os.fork()
        if pid == 0:  # the zygote: never returns into `up`
            code = 1
            try:
                os.close(read_end)
                code = _zygote_after_fork(theirs.fileno(), write_end, parent, self.preload)
            except BaseException:
                traceback.print_exc()
            finally:
                with contextlib.suppress(Exception):
                    sys.stdout.flush()
                    sys.stderr.flush()
                os._exit(code)
        os.close(write_end)
        return ForkedZygote(pid, os.fdopen(read_end, "rb"))

    def _lost(self) -> None:
        """The zygote is gone (or was never started): its actors got SIGTERM from PR_SET_PDEATHSIG."""
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        for pid in self._live:
            self._exits.setdefault(pid, -signal.SIGTERM)
        self._live.clear()

    def _handle(self, msg: dict) -> None:
        if "ready" in msg:  # (while waiting for a check's reply: the zygote finished its preload meanwhile)
            self._ready_reply = msg
        if "exited" in msg:
            pid = int(msg["exited"])
            self._live.discard(pid)
            self._exits[pid] = int(msg["code"])

    def _recv(self, timeout: float | None) -> dict | None:
        """One message from the zygote, or None on timeout; a closed link counts the zygote lost."""
        sock = self._sock
        if sock is None:
            return None
        ready, _, _ = select.select([sock], [], [], timeout)
        if not ready:
            return None
        data = sock.recv(MAX_MESSAGE)
        if not data:
            self._lost()
            return None
        return json.loads(data)

    def _request_reply(self, kind: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self._recv(left)
            if msg is None:
                if self._sock is None:
                    break
                continue
            if kind in msg:
                return msg
            self._handle(msg)
        raise RuntimeError(f"process start: no '{kind}' from the zygote within {timeout:g} s")

    def collect(self, timeout: float | None) -> None:
        """Take in the exit statuses the zygote has sent (waiting up to timeout for the first one)."""
        msg = self._recv(timeout)
        while msg is not None:
            self._handle(msg)
            msg = self._recv(0.0)

    def exit_code(self, pid: int) -> int | None:
        return self._exits.pop(pid, None)

    def start(self, name: str, runtime_dir: Path) -> ActorHandle:
        return self._fork("actor", actor_argv(name, runtime_dir), name)

    def check(self, cfg_json: str) -> str | None:
        """The run's files checked in a child forked from the zygote (its libraries are loaded already); the config
        travels in the request, over the private socketpair."""
        child = self._fork("preflight", [cfg_json], PREFLIGHT_NAME, early=True)  # forked before the preload
        assert child.stdout is not None
        with child.stdout:
            output = child.stdout.read().decode(errors="replace")  # until the child exits and the pipe closes
        return preflight_result(child.wait(), output)

    def _fork(self, entry: str, argv: list[str], name: str, early: bool = False) -> ZygoteChild:
        """Ask the zygote for a child. `early` (the check): without waiting for the preload; if the zygote is not
        running yet, the request is queued before it starts, so it is forked first."""
        request = json.dumps({"entry": entry, "argv": argv}).encode()
        if len(request) > MAX_MESSAGE:
            raise OSError(f"process start: the request for {name} is {len(request)} bytes (at most {MAX_MESSAGE})")
        read_end, write_end = os.pipe()
        try:
            if early and not self._running():
                self._launch(first=(request, write_end))
            else:
                sock = self._ensure_running() if not early else self._sock
                assert sock is not None
                socket.send_fds(sock, [request], [write_end])
        finally:
            os.close(write_end)  # the child holds the only write end: its exit closes the pipe
        reply = self._request_reply("started", READY_TIMEOUT_S)
        if "error" in reply:
            os.close(read_end)
            raise OSError(f"process start: the zygote could not fork {name}: {reply['error']}")
        pid = int(reply["started"])
        self._live.add(pid)
        return ZygoteChild(self, pid, os.fdopen(read_end, "rb"))

    def close(self) -> None:
        """Stop the zygote (its actors have been stopped by then); closing the link is its signal to exit. Closing
        twice is harmless."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._popen is not None:
            if not self._ready and self._popen.poll() is None:
                self._popen.terminate()  # still importing (a run that failed its checks): no need to wait for it
            try:
                self._popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._popen.kill()
                self._popen.wait()


def make_starter(method: StartMethod, preload: Iterable[str] = ()) -> ProcessStarter:
    return ZygoteStarter(preload) if method == "zygote" else SpawnStarter()


def open_starter(cfg: Config, launch: bool = True) -> ProcessStarter:
    """The run's process start. launch: start the zygote now, so it begins importing the run's actor modules at once
    (`up` leaves that to its check of the run's files, the zygote's first request)."""
    from deepnncar.runtime.process_config import actors_for

    modules = [f"deepnncar.actors.{spec.module}" for spec in actors_for(cfg)]
    starter = make_starter(cfg.runtime.process_start, modules)
    if launch:
        starter.start_service()
    return starter


def die_with_parent() -> None:
    """Ask Linux to SIGTERM this process when the supervisor dies, so no actor outlives it."""
    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


# --- the zygote's side ---------------------------------------------------------------------------------------------


def _send(sock: socket.socket, msg: dict) -> None:
    with contextlib.suppress(OSError):  # the supervisor is gone: nothing to tell
        sock.send(json.dumps(msg).encode())


def _run_child(entry: str, argv: list[str], out_fd: int, zygote_pid: int) -> int:
    """In the forked child: stdio to the supervisor's pipe, nothing else inherited, then the entry's main."""
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out_fd, 1)
    os.dup2(out_fd, 2)
    os.closerange(3, os.sysconf("SC_OPEN_MAX"))  # the link to the supervisor, pidfds, the pipe's original fd
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    die_with_parent()
    if os.getppid() != zygote_pid:  # the zygote died before PDEATHSIG was armed
        return 1
    name = argv[0] if entry == "actor" else PREFLIGHT_NAME
    _name_self(f"{COMM_PREFIX}{name}")
    # the entry point spawn runs as `-m deepnncar.actors` (or `-m deepnncar.runtime.preflight`), by the same name
    main: Callable[[list[str]], int] = importlib.import_module(ENTRIES[entry]).main
    return main(argv)


def _fork_child(entry: str, argv: list[str], out_fd: int) -> int:
    zygote_pid = os.getpid()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid != 0:
        os.close(out_fd)
        return pid
    code = 1
    try:
        code = _run_child(entry, argv, out_fd, zygote_pid)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        traceback.print_exc()
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)
    return 0  # not reached


def _request(sock: socket.socket) -> tuple[str, list[str], int] | None:
    """The next fork request (entry, argv, output fd); None once the supervisor has closed the link."""
    data, fds, _flags, _addr = socket.recv_fds(sock, MAX_MESSAGE, 1)
    if not data:
        return None
    try:
        request = json.loads(data)
        argv, entry = request["argv"], request.get("entry", "actor")
        if not (isinstance(argv, list) and all(isinstance(a, str) for a in argv)) or len(fds) != 1:
            raise ValueError("expected {'argv': [str, ...]} and one descriptor")
        if entry not in ENTRIES or (entry == "actor" and not argv):
            raise ValueError(f"no entry {entry!r} (one of {', '.join(ENTRIES)})")
    except (ValueError, KeyError, TypeError) as err:
        for fd in fds:
            os.close(fd)
        _send(sock, {"started": None, "error": f"bad request: {err}"})
        return _request(sock)
    return entry, argv, fds[0]


def serve(sock: socket.socket, children: dict[int, int] | None = None) -> None:
    """Fork a child per request; report each child's exit status as it is reaped (pidfds: no polling)."""
    children = {} if children is None else children
    while serve_once(sock, children, None):
        pass


def serve_once(sock: socket.socket, children: dict[int, int], timeout: float | None) -> bool:
    """Reap the children that exited and fork what was asked, waiting up to timeout (None: until something
    happens); False once the supervisor has closed the link (exiting then SIGTERMs any actor left:
    PR_SET_PDEATHSIG). children: pidfd -> pid."""
    watched: list[socket.socket | int] = [sock, *children]
    ready = select.select(watched, [], [], timeout)[0]
    for fd in ready:
        if not isinstance(fd, int):  # the supervisor's socket: requests are read below
            continue
        pid = children.pop(fd)
        os.close(fd)
        _, status = os.waitpid(pid, 0)
        _send(sock, {"exited": pid, "code": os.waitstatus_to_exitcode(status)})
    if sock not in ready:
        return True
    req = _request(sock)
    if req is None:
        return False
    entry, argv, out_fd = req
    try:
        pid = _fork_child(entry, argv, out_fd)
        children[os.pidfd_open(pid)] = pid
    except OSError as err:
        with contextlib.suppress(OSError):
            os.close(out_fd)  # fork failed: the descriptor is still ours
        _send(sock, {"started": None, "error": str(err)})
        return True
    _send(sock, {"started": pid})
    return True


def _zygote_after_fork(fd: int, out_fd: int, parent: int, preload: Iterable[str]) -> int:
    """In the zygote forked from `up`: stdio to its pipe, every other descriptor of `up` closed but the link, the
    signal handlers and environment a fresh zygote would have, then the zygote's life."""
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out_fd, 1)
    os.dup2(out_fd, 2)
    os.closerange(3, fd)
    os.closerange(fd + 1, os.sysconf("SC_OPEN_MAX"))
    for sig in (signal.SIGTERM, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # for a numpy imported after this (up has it loaded)
    die_with_parent()
    if os.getppid() != parent:  # `up` died before PDEATHSIG was armed
        return 1
    return zygote(socket.socket(fileno=fd), preload)


def zygote(sock: socket.socket, preload: Iterable[str]) -> int:
    """Import the preload list, say ready, then fork on request until the supervisor closes the link."""
    _name_self(ZYGOTE_COMM)
    # Ctrl-C reaches the whole process group: the supervisor stops the actors in order and then closes the link,
    # which ends the zygote; it must not die first and SIGTERM every actor at once (PR_SET_PDEATHSIG).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    children: dict[int, int] = {}  # pidfd -> pid
    try:
        for name in preload:
            # `up`'s check of the run's files is asked for before the zygote is ready: it is forked between two
            # imports, so the check and the rest of the preload run side by side (docs/results.md, "Start-up")
            if not serve_once(sock, children, 0.0):
                return 0  # `up` has gone (its check failed, or it was stopped)
            importlib.import_module(name)
    except Exception as err:  # an actor module that fails to import: the supervisor says so and stops
        _send(sock, {"ready": True, "ok": False, "error": f"{type(err).__name__}: {err}"})
        return 1
    # What was loaded stays out of the collector's reach: a collection in an actor then does not touch (and copy)
    # the pages of the objects it shares with the zygote and its siblings (docs/results.md, "Memory").
    gc.collect()
    gc.freeze()
    _send(sock, {"ready": True, "ok": True, "pid": os.getpid(), "t": time.monotonic()})
    serve(sock, children)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deepnncar.runtime.process_start")
    parser.add_argument("--fd", type=int, required=True, help="the zygote's end of the supervisor's socketpair")
    parser.add_argument("--preload", default="", help="comma-separated modules to import before forking")
    args = parser.parse_args(argv)
    die_with_parent()  # SIGTERM when the supervisor dies; the actors then get theirs from this process's death
    return zygote(socket.socket(fileno=args.fd), filter(None, args.preload.split(",")))


if __name__ == "__main__":
    sys.exit(main())
