"""Starting `deepnncar up` as a real process from a test: a private runtime directory and one command line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def private_env(folder: Path) -> dict[str, str]:
    """The run's runtime directory goes under `folder`, so a test can see that nothing is left behind."""
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(folder)
    return env


def up_command(folder: Path, *args: str) -> list[str]:
    """`deepnncar up` on the simulated HAL, quiet, with its report and actor log in `folder`."""
    return [
        sys.executable, "-m", "deepnncar.cli", "up", "--hal", "sim", "--quiet",
        "--report", str(folder / "r.json"), "--log", str(folder / "actors.log"), *args,
    ]  # fmt: skip


def start_up(folder: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        up_command(folder, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=private_env(folder)
    )


def run_up(folder: Path, *args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        up_command(folder, *args), capture_output=True, text=True, timeout=timeout, env=private_env(folder)
    )
