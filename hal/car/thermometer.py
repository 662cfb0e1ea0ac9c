"""The computing unit's temperature: sysfs thermal zone (milli-°C), `vcgencmd measure_temp` only as a fallback."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

_VCGENCMD_TEMP = re.compile(r"temp=([-+]?\d+(?:\.\d+)?)")


def parse_vcgencmd(output: str) -> float | None:
    """°C from vcgencmd's "temp=48.3'C", or None."""
    match = _VCGENCMD_TEMP.search(output)
    return float(match.group(1)) if match else None


class SysfsThermometer:
    """`Thermometer` reading a sysfs file of milli-°C; read_celsius() returns None when no reading is possible.

    vcgencmd forks a process per reading, so it is used only when the sysfs file does not exist (checked once).
    """

    def __init__(self, path: str | Path, use_vcgencmd: bool = True) -> None:
        self.path = Path(path)
        self._vcgencmd = shutil.which("vcgencmd") if use_vcgencmd and not self.path.exists() else None

    @property
    def source(self) -> str:
        """What is read: the sysfs path, or 'vcgencmd'."""
        return "vcgencmd" if self._vcgencmd else str(self.path)

    def read_celsius(self) -> float | None:
        if self._vcgencmd:
            return self._read_vcgencmd(self._vcgencmd)
        try:
            text = self.path.read_text(encoding="ascii").strip()
            return int(text) / 1000.0
        except (OSError, ValueError, UnicodeDecodeError):
            return None

    @staticmethod
    def _read_vcgencmd(exe: str) -> float | None:
        try:
            done = subprocess.run([exe, "measure_temp"], capture_output=True, text=True, timeout=2.0, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return parse_vcgencmd(done.stdout) if done.returncode == 0 else None
