"""A non-editable install works (issue 15, "The car's interface"): a wheel built from the tracked files holds every
module and the shipped configs, models and Q-tables, and installed into a fresh venv it runs `deepnncar --help`,
`deepnncar report --help` and a 5-second `up` on the simulated HAL from another directory.

The fresh venv gets the wheel with --no-deps; the heavy dependencies come from this venv's site-packages through a
.pth file (a plain path line, so this venv's editable-install hook is not run there), so nothing is downloaded."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from deepnncar import paths

pytestmark = pytest.mark.stack
ROOT = paths.project_root()
INSTALLED_AS = {
    "deepnncar": "deepnncar",
    "actors": "deepnncar/actors",
    "hal": "deepnncar/hal",
    "configs": "deepnncar/configs",
    "models": "deepnncar/models",
    "qtables": "deepnncar/qtables",
    "data": "deepnncar/data",
}


def tracked_files() -> list[str]:
    done = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=False)
    if done.returncode != 0:
        pytest.skip("needs a git checkout (the wheel is built from the tracked files)")
    return [f for f in done.stdout.decode().split("\0") if f]


def in_wheel(source: str) -> str | None:
    """Where a tracked file must be inside the wheel, or None when it is not shipped."""
    top, _, rest = source.partition("/")
    if top not in INSTALLED_AS or not rest:
        return None
    if top in ("deepnncar", "actors", "hal") and not (rest.endswith(".py") or rest == "py.typed"):
        return None
    return f"{INSTALLED_AS[top]}/{rest}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("setuptools")  # --no-build-isolation builds with this venv's setuptools
    src = tmp_path_factory.mktemp("src")
    for name in tracked_files():  # a clean copy: no stale build/ or egg-info from the checkout
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-w",
            str(out),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    (built,) = out.glob("deepnncar-*.whl")
    return built


def test_the_wheel_holds_every_module_and_the_shipped_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {w for f in tracked_files() if (w := in_wheel(f)) is not None}
    assert expected - names == set()
    for must in (
        "deepnncar/report/build.py",
        "deepnncar/lab/chaos_site/sitecustomize.py",
        "deepnncar/actors/__main__.py",
        "deepnncar/hal/car/pwm.py",
        "deepnncar/configs/default.yaml",
        "deepnncar/configs/tracks/track1.yaml",
        "deepnncar/models/lec.onnx",
        "deepnncar/qtables/dw-track1.npz",
    ):
        assert must in names
    assert {n.split("/")[0] for n in names} == {"deepnncar", wheel.name.split("-py3")[0] + ".dist-info"}
    assert "deepnncar/configs/car.yaml" not in names  # a car's calibration is not shipped


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True, timeout=120)
    python = root / "bin" / "python"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    Path(purelib, "deepnncar-test-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return root


def run_installed(cwd: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DEEPNNCAR_HOME", "PYTHONPATH", "XDG_RUNTIME_DIR")}
    env["TMPDIR"] = str(cwd)
    env["XDG_CONFIG_HOME"] = str(cwd / "xdg")
    return subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_the_installed_wheel_finds_its_own_files(venv: Path, tmp_path: Path) -> None:
    done = run_installed(
        tmp_path,
        venv / "bin" / "python",
        "-c",
        "import json, deepnncar, deepnncar.paths as p; print(json.dumps([deepnncar.__file__, "
        "str(p.configs_dir()), str(p.models_dir()), str(p.car_config_path())]))",
    )
    assert done.returncode == 0, done.stderr
    package, configs, models, car = (Path(x) for x in json.loads(done.stdout))
    site = package.parent.parent
    assert site.is_relative_to(venv)
    assert configs == site / "deepnncar" / "configs" and models == site / "deepnncar" / "models"
    assert car == tmp_path / "xdg" / "deepnncar" / "car.yaml"  # the calibration lives outside site-packages


def test_installed_commands_run_from_another_directory(venv: Path, tmp_path: Path) -> None:
    exe = venv / "bin" / "deepnncar"
    for args in (
        (exe, "--help"),
        (exe, "report", "--help"),
        (venv / "bin" / "python", "-m", "deepnncar.actors", "--help"),
    ):
        done = run_installed(tmp_path, *args)
        assert done.returncode == 0, (args, done.stderr)
        assert done.stdout.startswith("usage:")
    # dw: the run's checks load the shipped track, LEC model and Q-table from the wheel before any actor starts
    done = run_installed(
        tmp_path,
        exe,
        "up",
        "--hal",
        "sim",
        "--strategy",
        "dw",
        "--duration",
        "5",
        "--quiet",
        "--report",
        tmp_path / "r.json",
        "--log",
        tmp_path / "actors.log",
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["failure"] is None and not any(e["event"] == "restart" for e in report["events"])
    assert Path(report["config"]).is_relative_to(venv)
    assert "exited with status" not in done.stderr
    assert "Traceback" not in (tmp_path / "actors.log").read_text()
