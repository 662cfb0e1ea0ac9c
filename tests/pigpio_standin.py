"""A protocol-level stand-in for pigpiod, for testing the real `pigpio` client library on loopback.

It speaks pigpiod's socket protocol (https://abyz.me.uk/rpi/pigpio/sif.html), as the installed pigpio.py uses it:
- command: 16 bytes, little-endian uint32 cmd, p1, p2, p3; p3 is the length of an extension that follows
  (every plain command sends p3 = 0; e.g. HP sends p3 = 4 and the duty as a uint32 extension);
- response: 16 bytes, cmd, p1, p2 echoed and the int32 result (negative = pigpio error code) in the last word;
- notifications: a client's second socket sends NOIB (99) and from then on receives 12-byte reports
  `seqno:H flags:H tick:I level:I` (flags 0 = level change, NTFY_FLAGS_WDOG|gpio = watchdog timeout), for the GPIO
  bits set with NB (19) on the control socket; NC (21) closes it.

Scripts (pigs(1), "Scripts"; pigpio.py store_script/run_script/update_script/script_status/stop_script/
delete_script): PROC (38) stores a script and answers its id, PROCR (40) runs it with up to 10 parameters, PROCU (117)
overwrites its first parameters, PROCP (45) answers 44 and then 11 int32 (status, p0-p9), PROCS (41) stops it,
PROCD (39) deletes it. A running script is interpreted in its own thread with its own timing (MILS sleeps), for
the subset of the language the car's fail-safe uses: TAG, LD, LDA, STA, CMP, INR, DCR, ADD, SUB, JMP, JZ, JNZ, JM,
JP, MILS, HP, TICK, HALT; operands are constants, p0-p9 or v0-v149. As in pigpiod, a pigpio command's result (HP,
TICK) goes to the accumulator and the flags. Inside a script TICK is real time (CLOCK_MONOTONIC in µs, wrapping at
2^32): scripts run on their own timing, while the clients' TICK stays the manual clock of `set_tick`. Anything
else is refused at PROC (PI_BAD_SCRIPT), so a script the stand-in accepts uses only what it really interprets.

Every hardware PWM setting, from a client or from a script, is logged in `pwm_log` with its CLOCK_MONOTONIC time and
its source ("conn N" or "script N").

Every command is recorded (cmd, p1, p2, p3, extension, connection). Edges are injected with `emit_edge`.
The GPIO tick is a manual clock: `set_tick`, and `emit_edge` moves it to the edge's tick. The glitch filter and
watchdog settings are recorded but not simulated (use `emit_watchdog` to inject a watchdog report).

Stop every pigpio.pi (pi.stop()) before closing the stand-in: pigpio's notification thread spins on a socket the
daemon closed under it.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

# Command numbers (pigpio.py _PI_CMD_*).
MODES, MODEG, PUD, READ, WRITE = 0, 1, 2, 3, 4
WDOG, BR1, TICK, HWVER = 9, 10, 16, 17
NB, NP, NC, PIGPV = 19, 20, 21, 26
HP, FG, FN, NOIB = 86, 97, 98, 99
PROC, PROCD, PROCR, PROCS, PROCP, PROCU = 38, 39, 40, 41, 45, 117

# Error codes (pigpio.py PI_*).
PI_BAD_USER_GPIO, PI_BAD_GPIO, PI_BAD_MODE, PI_BAD_LEVEL = -2, -3, -4, -5
PI_BAD_WDOG_TIMEOUT, PI_BAD_HANDLE, PI_NOT_PERMITTED, PI_UNKNOWN_COMMAND = -15, -25, -41, -88
PI_NOT_HPWM_GPIO, PI_BAD_HPWM_FREQ, PI_BAD_HPWM_DUTY, PI_BAD_FILTER = -95, -96, -97, -125
PI_BAD_SCRIPT, PI_BAD_SCRIPT_ID, PI_NO_SCRIPT_ROOM, PI_TOO_MANY_PARAM = -47, -48, -57, -61
PI_SCRIPT_NOT_READY = -62
# script run status (pigpio.py PI_SCRIPT_*)
PI_SCRIPT_INITING, PI_SCRIPT_HALTED, PI_SCRIPT_RUNNING, PI_SCRIPT_WAITING, PI_SCRIPT_FAILED = 0, 1, 2, 3, 4
MAX_SCRIPTS, MAX_SCRIPT_PARAMS, MAX_SCRIPT_VARS = 32, 10, 150

NTFY_FLAGS_WDOG = 1 << 5
HPWM_GPIOS = frozenset({12, 13, 18, 19, 40, 41, 45, 52, 53})
_CMD = struct.Struct("<IIII")
_RESPONSE = struct.Struct("<IIIi")
_REPORT = struct.Struct("<HHII")
_MAX_EXTENSION = 1 << 16


@dataclass(frozen=True)
class Command:
    """One command as received."""

    cmd: int
    p1: int
    p2: int
    p3: int
    ext: bytes
    conn: int

    def ext_u32(self) -> int:
        """The extension's first uint32 (e.g. HP's duty)."""
        return int(struct.unpack_from("<I", self.ext)[0])


@dataclass(frozen=True)
class PwmChange:
    """One hardware PWM setting as the daemon applied it."""

    t: float  # time.monotonic() when applied
    gpio: int
    frequency: int
    duty: int  # millionths
    source: str  # "conn N" (a client's HP) or "script N" (a stored script's HP)


# the script subset: opcode -> operand kinds ("r" register p0-p9/v0-v149, "x" register or constant, "L" tag)
_SCRIPT_OPS: dict[str, str] = {
    "tag": "L", "ld": "rx", "lda": "x", "sta": "r", "cmp": "x", "inr": "r", "dcr": "r", "add": "x", "sub": "x",
    "jmp": "L", "jz": "L", "jnz": "L", "jm": "L", "jp": "L", "mils": "x", "hp": "xxx", "tick": "", "halt": "",
}  # fmt: skip


def _to_i32_value(value: int) -> int:
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value & (1 << 31) else value


def _operand(token: str, kind: str) -> tuple[str, int] | None:
    """('p'|'v'|'c', n) or None when the token does not fit the kind."""
    if token[:1] in ("p", "v") and token[1:].isdigit():
        n = int(token[1:])
        limit = MAX_SCRIPT_PARAMS if token[0] == "p" else MAX_SCRIPT_VARS
        return (token[0], n) if n < limit else None
    if kind == "r":
        return None
    try:
        return ("c", int(token, 0))
    except ValueError:
        return None


def parse_script(text: str) -> list[tuple[str, list[tuple[str, int]]]] | None:
    """The script as (opcode, operands) instructions, or None if it uses anything outside the subset."""
    tokens = text.lower().split()
    program: list[tuple[str, list[tuple[str, int]]]] = []
    tags: set[int] = set()
    i = 0
    while i < len(tokens):
        op = tokens[i]
        kinds = _SCRIPT_OPS.get(op)
        if kinds is None:
            return None
        args = tokens[i + 1 : i + 1 + len(kinds)]
        if len(args) != len(kinds):
            return None
        operands = []
        for token, kind in zip(args, kinds, strict=True):
            if kind == "L":
                if not token.isdigit():
                    return None
                operands.append(("c", int(token)))
                continue
            parsed = _operand(token, kind)
            if parsed is None:
                return None
            operands.append(parsed)
        if op == "tag":
            if operands[0][1] in tags:
                return None
            tags.add(operands[0][1])
        program.append((op, operands))
        i += 1 + len(kinds)
    jumps = {o[0][1] for op, o in program if op.startswith("j")}
    return program if jumps <= tags else None


@dataclass
class _Script:
    ident: int
    program: list[tuple[str, list[tuple[str, int]]]]
    params: list[int] = field(default_factory=lambda: [0] * MAX_SCRIPT_PARAMS)
    status: int = PI_SCRIPT_HALTED
    stop: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


@dataclass
class _Conn:
    ident: int
    sock: socket.socket
    send_lock: threading.Lock = field(default_factory=threading.Lock)

    def send(self, data: bytes) -> bool:
        try:
            with self.send_lock:
                self.sock.sendall(data)
            return True
        except OSError:
            return False


@dataclass
class _Notify:
    conn: _Conn
    bits: int = 0
    seqno: int = 0
    open: bool = True


class PigpioStandin:
    """A fake pigpiod on 127.0.0.1 (ephemeral port), one thread per client connection."""

    def __init__(self, *, hardware_revision: int = 0xA02082, version: int = 79, start_tick: int = 1_000_000) -> None:
        self.hardware_revision = hardware_revision
        self.version = version
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._commands: list[Command] = []
        self._tick = start_tick % (1 << 32)
        self._levels = 0
        self._modes: dict[int, int] = {}
        self.pwm: dict[int, tuple[int, int]] = {}
        """gpio -> (frequency, duty in millionths) of the hardware PWM, as last set."""
        self.glitch_filters: dict[int, int] = {}
        self.watchdogs: dict[int, int] = {}
        self._notifies: dict[int, _Notify] = {}
        self._faults: dict[tuple[int, int | None], int] = {}
        self._next_handle = 0
        self._conns: dict[int, _Conn] = {}
        self._next_conn = 0
        self._scripts: dict[int, _Script] = {}
        self.pwm_log: list[PwmChange] = []
        """Every hardware PWM setting applied (clients' and scripts'), oldest first."""
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port: int = self._server.getsockname()[1]
        self._closed = False
        self._accepter = threading.Thread(target=self._accept_loop, name="pigpio-standin-accept", daemon=True)
        self._accepter.start()

    # ---- test API ----------------------------------------------------------------------------------------------

    def __enter__(self) -> PigpioStandin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def commands(self, cmd: int | None = None) -> list[Command]:
        """Commands received so far, oldest first (only those numbered cmd, if given)."""
        with self._lock:
            return [c for c in self._commands if cmd is None or c.cmd == cmd]

    def hardware_pwm_calls(self) -> list[tuple[int, int, int]]:
        """Every HP command as (gpio, frequency, duty millionths)."""
        return [(c.p1, c.p2, c.ext_u32()) for c in self.commands(HP)]

    def pwm_changes(self, gpio: int | None = None, since: float = 0.0) -> list[PwmChange]:
        """The PWM log from time `since` on (only for `gpio`, if given)."""
        with self._lock:
            return [c for c in self.pwm_log if c.t >= since and (gpio is None or c.gpio == gpio)]

    def scripts(self) -> dict[int, tuple[int, list[int]]]:
        """Stored scripts: id -> (run status, parameters)."""
        with self._lock:
            return {i: (sc.status, list(sc.params)) for i, sc in self._scripts.items()}

    def clear_commands(self) -> None:
        with self._lock:
            self._commands.clear()

    def wait_for(self, predicate: Callable[[list[Command]], bool], timeout: float = 5.0) -> bool:
        """Block until predicate(commands) holds (True) or timeout seconds pass (False)."""
        with self._changed:
            return self._changed.wait_for(lambda: predicate(self._commands), timeout=timeout)

    def fail_command(self, cmd: int, error: int, p1: int | None = None) -> None:
        """From now on answer `cmd` (only with this p1, if given) with pigpio error code `error` (negative)."""
        with self._lock:
            self._faults[(cmd, p1)] = error

    def set_tick(self, tick: int) -> None:
        with self._lock:
            self._tick = tick % (1 << 32)

    def notify_bits(self) -> int:
        """The union of GPIO bits monitored by open notification channels."""
        with self._lock:
            return self._monitored_bits()

    def emit_edge(self, gpio: int, level: int, tick: int) -> int:
        """Set `gpio` to `level` at `tick`, and report it to every notification channel watching it.

        Returns how many channels the report was sent to.
        """
        with self._lock:
            self._tick = tick % (1 << 32)
            self._levels = self._levels | (1 << gpio) if level else self._levels & ~(1 << gpio)
            targets = self._reports_for(gpio, flags=0)
        return sum(conn.send(report) for conn, report in targets)

    def emit_watchdog(self, gpio: int, tick: int) -> int:
        """A watchdog timeout report for `gpio` (the client calls back with level 2 = TIMEOUT)."""
        with self._lock:
            self._tick = tick % (1 << 32)
            targets = self._reports_for(gpio, flags=NTFY_FLAGS_WDOG | gpio)
        return sum(conn.send(report) for conn, report in targets)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            conns = list(self._conns.values())
            scripts = list(self._scripts.values())
        for script in scripts:
            script.stop.set()
        _shutdown(self._server)  # shutdown wakes the blocked accept() on Linux; close alone does not
        for conn in conns:
            _shutdown(conn.sock)
        self._accepter.join(timeout=2.0)

    # ---- server ------------------------------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        while True:
            try:
                sock, _ = self._server.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                if self._closed:
                    _shutdown(sock)
                    return
                conn = _Conn(self._next_conn, sock)
                self._next_conn += 1
                self._conns[conn.ident] = conn
            threading.Thread(target=self._serve, args=(conn,), name=f"pigpio-standin-{conn.ident}", daemon=True).start()

    def _serve(self, conn: _Conn) -> None:
        try:
            while True:
                header = _recv_exact(conn.sock, _CMD.size)
                if header is None:
                    return
                cmd, p1, p2, p3 = _CMD.unpack(header)
                ext = b""
                if p3:
                    if p3 > _MAX_EXTENSION:
                        return
                    ext = _recv_exact(conn.sock, p3)
                    if ext is None:
                        return
                with self._changed:
                    self._commands.append(Command(cmd, p1, p2, p3, ext, conn.ident))
                    result = self._execute(conn, cmd, p1, p2, ext)
                    self._changed.notify_all()
                data = b""
                if isinstance(result, bytes):  # PROCP: the count in the response, the data after it
                    data, result = result, len(result)
                conn.send(_RESPONSE.pack(cmd, p1, p2, _to_i32(result)) + data)
                if cmd == NC and self._is_own_notify(conn, p1):
                    return  # the client's notification socket asked to close itself
        finally:
            self._drop(conn)

    def _drop(self, conn: _Conn) -> None:
        with self._lock:
            self._conns.pop(conn.ident, None)
            for notify in self._notifies.values():
                if notify.conn is conn:
                    notify.open = False
        _shutdown(conn.sock)

    def _is_own_notify(self, conn: _Conn, handle: int) -> bool:
        with self._lock:
            notify = self._notifies.get(handle)
            return notify is not None and notify.conn is conn

    # ---- commands (called with the lock held) ------------------------------------------------------------------

    def _execute(self, conn: _Conn, cmd: int, p1: int, p2: int, ext: bytes) -> int | bytes:
        fault = self._faults.get((cmd, p1), self._faults.get((cmd, None)))
        if fault is not None:
            return fault
        handler = {
            MODES: self._modes_cmd,
            MODEG: lambda a, b, e: self._modes.get(a, 0) if a <= 53 else PI_BAD_GPIO,
            PUD: lambda a, b, e: 0 if a <= 53 and b <= 2 else PI_BAD_GPIO,
            READ: lambda a, b, e: (self._levels >> a) & 1 if a <= 53 else PI_BAD_GPIO,
            WRITE: self._write_cmd,
            WDOG: self._wdog_cmd,
            BR1: lambda a, b, e: self._levels,
            TICK: lambda a, b, e: self._tick,
            HWVER: lambda a, b, e: self.hardware_revision,
            PIGPV: lambda a, b, e: self.version,
            NB: self._nb_cmd,
            NP: self._np_cmd,
            NC: self._nc_cmd,
            HP: self._hp_cmd,
            FG: self._fg_cmd,
            FN: self._fg_cmd,
            PROC: self._proc_cmd,
            PROCR: self._procr_cmd,
            PROCU: self._procu_cmd,
            PROCS: self._procs_cmd,
            PROCD: self._procd_cmd,
            PROCP: self._procp_cmd,
        }.get(cmd)
        if cmd == NOIB:
            return self._noib_cmd(conn)
        if cmd == HP:
            return self._hp_cmd(p1, p2, ext, source=f"conn {conn.ident}")
        if handler is None:
            return PI_UNKNOWN_COMMAND
        return handler(p1, p2, ext)

    def _modes_cmd(self, gpio: int, mode: int, ext: bytes) -> int:
        if gpio > 53:
            return PI_BAD_GPIO
        if mode > 7:
            return PI_BAD_MODE
        self._modes[gpio] = mode
        return 0

    def _write_cmd(self, gpio: int, level: int, ext: bytes) -> int:
        if gpio > 53:
            return PI_BAD_GPIO
        if level > 1:
            return PI_BAD_LEVEL
        self._levels = self._levels | (1 << gpio) if level else self._levels & ~(1 << gpio)
        return 0

    def _wdog_cmd(self, gpio: int, timeout_ms: int, ext: bytes) -> int:
        if gpio > 31:
            return PI_BAD_USER_GPIO
        if timeout_ms > 60_000:
            return PI_BAD_WDOG_TIMEOUT
        self.watchdogs[gpio] = timeout_ms
        return 0

    def _fg_cmd(self, gpio: int, steady_us: int, ext: bytes) -> int:
        if gpio > 31:
            return PI_BAD_USER_GPIO
        if steady_us > 300_000:
            return PI_BAD_FILTER
        self.glitch_filters[gpio] = steady_us
        return 0

    def _hp_cmd(self, gpio: int, freq: int, ext: bytes, source: str = "") -> int:
        if len(ext) != 4:
            return PI_BAD_HPWM_DUTY
        return self._hardware_pwm(gpio, freq, struct.unpack("<I", ext)[0], source)

    def _hardware_pwm(self, gpio: int, freq: int, duty: int, source: str) -> int:
        if gpio not in HPWM_GPIOS:
            return PI_NOT_HPWM_GPIO
        if not 0 <= freq <= 125_000_000:
            return PI_BAD_HPWM_FREQ
        if not 0 <= duty <= 1_000_000:
            return PI_BAD_HPWM_DUTY
        self.pwm[gpio] = (freq, duty)
        self.pwm_log.append(PwmChange(time.monotonic(), gpio, freq, duty, source))
        return 0

    # ---- scripts (commands called with the lock held; the interpreter takes it per instruction) -------------

    def _proc_cmd(self, p1: int, p2: int, ext: bytes) -> int:
        program = parse_script(ext.decode("ascii", "replace"))
        if program is None:
            return PI_BAD_SCRIPT
        free = [i for i in range(MAX_SCRIPTS) if i not in self._scripts]
        if not free:
            return PI_NO_SCRIPT_ROOM
        self._scripts[free[0]] = _Script(free[0], program)
        return free[0]

    def _script_params(self, ext: bytes) -> list[int] | None:
        if len(ext) % 4 or len(ext) // 4 > MAX_SCRIPT_PARAMS:
            return None
        return [_to_i32_value(v) for v in struct.unpack(f"<{len(ext) // 4}I", ext)]

    def _script_with_params(self, script_id: int, ext: bytes) -> tuple[_Script, list[int]] | int:
        """The script and the parameters in the extension, or the pigpio error code."""
        script = self._scripts.get(script_id)
        if script is None:
            return PI_BAD_SCRIPT_ID
        params = self._script_params(ext)
        return PI_TOO_MANY_PARAM if params is None else (script, params)

    def _procr_cmd(self, script_id: int, p2: int, ext: bytes) -> int:
        found = self._script_with_params(script_id, ext)
        if isinstance(found, int):
            return found
        script, params = found
        if script.status in (PI_SCRIPT_RUNNING, PI_SCRIPT_WAITING):
            return 0  # pigpio ignores a run of a running script
        script.params[: len(params)] = params
        script.stop = threading.Event()
        script.status = PI_SCRIPT_RUNNING
        script.thread = threading.Thread(
            target=self._interpret, args=(script,), name=f"pigpio-standin-script-{script_id}", daemon=True
        )
        script.thread.start()
        return 0

    def _procu_cmd(self, script_id: int, p2: int, ext: bytes) -> int:
        found = self._script_with_params(script_id, ext)
        if isinstance(found, int):
            return found
        script, params = found
        script.params[: len(params)] = params
        return 0

    def _procs_cmd(self, script_id: int, p2: int, ext: bytes) -> int:
        script = self._scripts.get(script_id)
        if script is None:
            return PI_BAD_SCRIPT_ID
        script.stop.set()
        script.status = PI_SCRIPT_HALTED
        return 0

    def _procd_cmd(self, script_id: int, p2: int, ext: bytes) -> int:
        script = self._scripts.pop(script_id, None)
        if script is None:
            return PI_BAD_SCRIPT_ID
        script.stop.set()
        return 0

    def _procp_cmd(self, script_id: int, p2: int, ext: bytes) -> int | bytes:
        script = self._scripts.get(script_id)
        if script is None:
            return PI_BAD_SCRIPT_ID
        return struct.pack("<11i", script.status, *script.params)

    def _interpret(self, script: _Script) -> None:
        """Run the script until HALT, the end, a stop or a delete. One instruction at a time under the lock; MILS
        sleeps outside it, so clients keep being served."""
        labels = {ops[0][1]: pc for pc, (op, ops) in enumerate(script.program) if op == "tag"}
        variables = [0] * MAX_SCRIPT_VARS
        acc = flags = 0
        pc = 0
        stop = script.stop

        def get(operand: tuple[str, int]) -> int:
            kind, n = operand
            return script.params[n] if kind == "p" else variables[n] if kind == "v" else _to_i32_value(n)

        def put(operand: tuple[str, int], value: int) -> None:
            kind, n = operand
            (script.params if kind == "p" else variables)[n] = _to_i32_value(value)

        while pc < len(script.program) and not stop.is_set():
            op, ops = script.program[pc]
            pc += 1
            if op == "mils":
                if stop.wait(max(0, get(ops[0])) / 1000.0):
                    return
                continue
            with self._lock:
                if stop.is_set():
                    return
                if op == "ld":
                    put(ops[0], get(ops[1]))
                elif op == "lda":
                    acc = get(ops[0])
                elif op == "sta":
                    put(ops[0], acc)
                elif op == "cmp":
                    flags = _to_i32_value(acc - get(ops[0]))
                elif op in ("inr", "dcr"):
                    put(ops[0], get(ops[0]) + (1 if op == "inr" else -1))
                    flags = get(ops[0])
                elif op in ("add", "sub"):
                    acc = flags = _to_i32_value(acc + get(ops[0]) * (1 if op == "add" else -1))
                elif op == "hp":
                    g, f, d = (get(o) for o in ops)
                    acc = flags = self._hardware_pwm(g, f, d, f"script {script.ident}")
                    if acc < 0:
                        script.status = PI_SCRIPT_FAILED
                        return
                    self._changed.notify_all()
                elif op == "tick":
                    acc = flags = _to_i32_value(int(time.monotonic() * 1e6))
                elif op == "halt":
                    break
                elif op != "tag":  # jumps
                    taken = {"jmp": True, "jz": flags == 0, "jnz": flags != 0, "jm": flags < 0, "jp": flags >= 0}[op]
                    if taken:
                        pc = labels[ops[0][1]]
        with self._lock:
            if not stop.is_set():
                script.status = PI_SCRIPT_HALTED

    def _noib_cmd(self, conn: _Conn) -> int:
        handle = self._next_handle
        self._next_handle += 1
        self._notifies[handle] = _Notify(conn)
        return handle

    def _nb_cmd(self, handle: int, bits: int, ext: bytes) -> int:
        notify = self._notifies.get(handle)
        if notify is None or not notify.open:
            return PI_BAD_HANDLE
        notify.bits = bits
        return 0

    def _np_cmd(self, handle: int, bits: int, ext: bytes) -> int:
        return self._nb_cmd(handle, 0, ext)

    def _nc_cmd(self, handle: int, bits: int, ext: bytes) -> int:
        notify = self._notifies.get(handle)
        if notify is None or not notify.open:
            return PI_BAD_HANDLE
        notify.open = False
        return 0

    def _monitored_bits(self) -> int:
        bits = 0
        for notify in self._notifies.values():
            if notify.open:
                bits |= notify.bits
        return bits

    def _reports_for(self, gpio: int, flags: int) -> list[tuple[_Conn, bytes]]:
        out = []
        for notify in self._notifies.values():
            if notify.open and notify.bits & (1 << gpio):
                out.append((notify.conn, _REPORT.pack(notify.seqno, flags, self._tick, self._levels)))
                notify.seqno = (notify.seqno + 1) & 0xFFFF
        return out


def _recv_exact(sock: socket.socket, n: int) -> bytes | None:
    buf = bytearray()
    while len(buf) < n:
        try:
            chunk = sock.recv(n - len(buf))
        except OSError:
            return None
        if not chunk:
            return None
        buf.extend(chunk)
    return bytes(buf)


def _to_i32(value: int) -> int:
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value & (1 << 31) else value


def _shutdown(sock: socket.socket) -> None:
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    sock.close()
