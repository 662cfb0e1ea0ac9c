"""The car's install (`pip install deepnncar`, no extras: docs/car-setup.md) runs the car without the simulator's
and the lab's libraries. Every process of the run gets a sitecustomize that makes importing SciPy, Matplotlib,
Gymnasium, tqdm or torch fail, as it would on a Pi where they are not installed; then `deepnncar --help`,
`deepnncar up --hal car --help` and a real `up --hal car` (dw: every car actor, the LEC and the Q-table; a
recorded video for the webcam, the pigpiod stand-in) must work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from pigpio_standin import PigpioStandin

from deepnncar.lab.faults import write_track_video

NOT_ON_THE_CAR = ("scipy", "matplotlib", "gymnasium", "tqdm", "torch")

BLOCKER = f'''
"""Test only: these packages are not installed here (the car's install)."""
import importlib.abc
import sys

_ABSENT = {NOT_ON_THE_CAR!r}


class _NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in _ABSENT:
            raise ModuleNotFoundError(f"No module named {{name!r}} (not in the car's install)", name=name)
        return None


sys.meta_path.insert(0, _NotInstalled())
'''


def car_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(BLOCKER)
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH", "")) if p)
    env["TMPDIR"] = str(tmp_path)
    env.update(extra)
    return env


def deepnncar(env: dict[str, str], *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", *args], capture_output=True, text=True, env=env, timeout=timeout
    )


def test_the_blocker_blocks(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", "import scipy"], capture_output=True, text=True, env=car_env(tmp_path), timeout=60
    )
    assert done.returncode != 0 and "not in the car's install" in done.stderr


def test_help_without_the_lab(tmp_path: Path) -> None:
    env = car_env(tmp_path)
    for args in (("--help",), ("up", "--hal", "car", "--help")):
        done = deepnncar(env, *args)
        assert done.returncode == 0, done.stderr
        assert "usage:" in done.stdout


def test_the_simulator_without_the_sim_extra_is_one_line(tmp_path: Path) -> None:
    """A track built before is cached (deepnncar/sim/track.py): the cold cache of a new install needs SciPy."""
    env = car_env(tmp_path, DEEPNNCAR_CACHE=str(tmp_path / "cache"))
    done = deepnncar(env, "up", "--hal", "sim", "--duration", "2", "--quiet")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "track1.yaml: the simulated track needs SciPy: pip install 'deepnncar[sim]'" in lines[0]
    assert "Traceback" not in done.stderr


@pytest.fixture
def standin() -> Iterator[PigpioStandin]:
    with PigpioStandin() as server:
        yield server


@pytest.mark.stack
def test_up_on_the_car_hal_without_the_lab(tmp_path: Path, standin: PigpioStandin) -> None:
    video = write_track_video(tmp_path / "track.avi", seconds=20)
    env = car_env(tmp_path, PIGPIO_ADDR="127.0.0.1", PIGPIO_PORT=str(standin.port))
    report = tmp_path / "r.json"
    done = deepnncar(
        env, "up", "--hal", "car", "--quiet", "--strategy", "dw", "--duration", "12",
        "--set", f"car.camera_source={video}", "--report", str(report), "--log", str(tmp_path / "actors.log"),
        timeout=240,
    )  # fmt: skip
    log = (tmp_path / "actors.log").read_text() if (tmp_path / "actors.log").exists() else ""
    assert done.returncode == 0, done.stderr + log[-2000:]
    assert "not in the car's install" not in log, log[-2000:]
    data = json.loads(report.read_text())
    assert data["hal"] == "car" and data["cycles"] > 0, data
    assert {"lec", "rl", "cv", "dma", "gpio"} <= set(data["actors"])
    assert all(a["restarts"] == 0 for a in data["actors"].values()), data["actors"]
    assert data["decision_sources"], data
