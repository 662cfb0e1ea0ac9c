"""The actors' output: every line goes to the run's log file, and the supervisor keeps each actor's last line so it
can say on the terminal why an actor stopped (docs/car-setup.md, "When something is wrong")."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import IO


class LogSink:
    """The run's shared log file, written whole lines at a time from several threads.

    It also has the text-stream `write`/`flush` pair, so a `logging.StreamHandler` can write to it.
    """

    def __init__(self, file: IO[bytes], path: Path | None = None) -> None:
        self.path = path
        self._file = file
        self._lock = threading.Lock()

    def write_bytes(self, data: bytes) -> None:
        with self._lock:
            self._file.write(data)
            self._file.flush()

    def write(self, text: str) -> int:
        self.write_bytes(text.encode("utf-8", "replace"))
        return len(text)

    def flush(self) -> None:
        pass  # every write is flushed


class OutputTap:
    """Copies one actor process's stdout and stderr (one pipe) into the log, remembering its last line and the last
    one-line user error it printed (`deepnncar NAME: where: problem`, from `deepnncar.actors.__main__`)."""

    def __init__(self, name: str, stream: IO[bytes], sink: LogSink) -> None:
        self.last_line = ""
        self.user_error: str | None = None
        self._prefix = f"deepnncar {name}: "
        self._sink = sink
        self._thread = threading.Thread(target=self._pump, args=(stream,), name=f"tap-{name}", daemon=True)
        self._thread.start()

    def _pump(self, stream: IO[bytes]) -> None:
        with stream:
            for raw in iter(stream.readline, b""):
                self._sink.write_bytes(raw if raw.endswith(b"\n") else raw + b"\n")
                text = raw.decode("utf-8", "replace").strip()
                if not text:
                    continue
                self.last_line = text
                if text.startswith(self._prefix):
                    self.user_error = text

    def finish(self, timeout_s: float = 1.0) -> str:
        """Wait (briefly) for the pipe to drain after the process exited; the last line it wrote, or ""."""
        self._thread.join(timeout_s)
        return self.last_line
