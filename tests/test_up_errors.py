"""`deepnncar up` says what is wrong (issue 17): checks before any actor starts on the car HAL, an actor's user error
(exit status 2) stops the run with its line and exit 2, any other crash prints its last line once and restarts with
backoff, and the car's figures come from the opto-coupler and the thermometer.

The car HAL runs against the pigpiod stand-in (tests/pigpio_standin.py) on loopback, with a video file as camera."""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from pigpio_standin import HP, PI_NOT_PERMITTED, PigpioStandin
from stack_helpers import private_env

from deepnncar.config import load_config
from deepnncar.runtime.supervisor import Supervisor

pytestmark = pytest.mark.stack

NEUTRAL_HPWM = 150_000  # 15 % duty in hardware_PWM's millionths
TACHO_PIN = 21
PULSE_PERIOD_US = 500_000  # one 0.251 m revolution every 0.5 s: 0.503 m/s


def write_video(path: Path, seconds: float, fps: float = 30.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (320, 240))
    assert writer.isOpened()
    frame = np.full((240, 320, 3), (200, 120, 40), np.uint8)  # the blue tarp, no tape
    for _ in range(int(seconds * fps)):
        writer.write(frame)
    writer.release()
    return path


@pytest.fixture
def standin() -> Iterator[PigpioStandin]:
    with PigpioStandin() as daemon:
        yield daemon


@pytest.fixture
def closed_port() -> int:
    """A loopback port where no pigpiod listens (a stand-in's, after it closed)."""
    daemon = PigpioStandin()
    port = daemon.port
    daemon.close()
    return port


def car_sets(port: int, camera: Path | str, *extra: str) -> list[str]:
    sets = {
        "car.pigpio_host": "127.0.0.1",
        "car.pigpio_port": str(port),
        "car.esc_arm_s": "0",
        "car.camera_source": str(camera),
    }
    args = [f"--set={k}={v}" for k, v in sets.items()]
    return [*args, *(f"--set={e}" for e in extra)]


def up(
    folder: Path, *args: str, env: dict[str, str] | None = None, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    cmd = [
        sys.executable,
        "-m",
        "deepnncar.cli",
        "up",
        "--strategy",
        "cv",
        "--log",
        str(folder / "actors.log"),
        "--report",
        str(folder / "r.json"),
        *args,
    ]
    return subprocess.run(
        cmd, capture_output=True, text=True, timeout=timeout, env=env or private_env(folder), cwd=folder
    )


def up_until(
    folder: Path,
    seen: Callable[[], bool],
    *args: str,
    env: dict[str, str] | None = None,
    settle_s: float = 0.0,
    timeout: float = 150,
) -> subprocess.CompletedProcess[str]:
    """`up` until `seen()` holds (then `settle_s` more), stopped with SIGTERM as systemd stops it: robust to a slow,
    shared machine where a fixed --duration may end before the actors are up."""
    out, err = folder / "up.stdout", folder / "up.stderr"
    cmd = [
        sys.executable,
        "-m",
        "deepnncar.cli",
        "up",
        "--strategy",
        "cv",
        "--log",
        str(folder / "actors.log"),
        "--report",
        str(folder / "r.json"),
        "--duration",
        "600",
        *args,
    ]
    with open(out, "w") as fo, open(err, "w") as fe:
        proc = subprocess.Popen(cmd, stdout=fo, stderr=fe, text=True, env=env or private_env(folder), cwd=folder)
        try:
            deadline = time.monotonic() + timeout
            while not seen() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.2)
            time.sleep(settle_s)
            proc.send_signal(signal.SIGTERM)
            code = proc.wait(30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return subprocess.CompletedProcess(cmd, code, out.read_text(), err.read_text())


def text_of(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def error_lines(stderr: str) -> list[str]:
    """stderr without the live status line (it redraws with \\r ... ESC[K)."""
    out = []
    for raw in stderr.splitlines():
        line = raw.split("\r")[-1].replace("\x1b[K", "").strip()
        if line and not line.startswith("t "):
            out.append(line)
    return out


# --- checks before any actor (car HAL) -----------------------------------------------------------------------------
def test_pigpiod_down_is_one_line_and_exit_2_before_any_actor(tmp_path: Path, closed_port: int) -> None:
    done = up(tmp_path, "--mode", "autonomous", "--hal", "car", *car_sets(closed_port, tmp_path / "none.avi"))
    assert done.returncode == 2
    assert error_lines(done.stderr) == [
        f"deepnncar up: pigpiod at 127.0.0.1:{closed_port}: not running; start it with: sudo pigpiod"
    ]
    assert done.stdout == ""
    assert not (tmp_path / "actors.log").exists()  # no actor was started


def test_missing_camera_is_one_line_and_exit_2_before_any_actor(tmp_path: Path, standin: PigpioStandin) -> None:
    missing = tmp_path / "no-such-camera.avi"
    done = up(tmp_path, "--hal", "car", *car_sets(standin.port, tmp_path / "x"), "--camera", str(missing))
    assert done.returncode == 2
    assert error_lines(done.stderr) == [f"deepnncar up: camera {missing}: cannot open: no such file or device"]
    assert not (tmp_path / "actors.log").exists()
    assert standin.hardware_pwm_calls() == []  # nobody touched the outputs


def test_camera_flag_needs_the_car_hal(tmp_path: Path) -> None:
    done = up(tmp_path, "--hal", "sim", "--camera", "0")
    assert done.returncode == 2
    assert error_lines(done.stderr) == [
        "deepnncar up: --camera: only with --hal car (the simulated HAL renders its own camera view)"
    ]


def project_home(tmp_path: Path) -> Path:
    """A DEEPNNCAR_HOME with the shipped default config, tracks, model and Q-table, and no car config yet."""
    from deepnncar import paths

    home = tmp_path / "home"
    (home / "configs").mkdir(parents=True)
    for shipped in ("models", "qtables"):
        (home / shipped).symlink_to(paths.project_root() / shipped)
    (home / "configs" / "tracks").symlink_to(paths.tracks_dir())
    shutil.copy2(paths.configs_dir() / "default.yaml", home / "configs" / "default.yaml")
    return home


def test_up_on_the_car_loads_the_calibrated_car_yaml(tmp_path: Path, closed_port: int) -> None:
    """configs/car.yaml is what `up --hal car` loads without --config; the pigpiod host it names shows in the error.
    --config still wins."""
    home = project_home(tmp_path)
    (home / "configs" / "car.yaml").write_text(
        f"hal: car\ncar:\n  pigpio_host: 127.0.0.1\n  pigpio_port: {closed_port}\n"
    )
    env = private_env(tmp_path) | {
        "DEEPNNCAR_HOME": str(home),
        "PIGPIO_ADDR": "localhost",
        "PIGPIO_PORT": str(closed_port),
    }
    done = up(tmp_path, "--hal", "car", env=env)
    assert done.returncode == 2
    assert error_lines(done.stderr) == [  # car.yaml's host, not the environment's
        f"deepnncar up: pigpiod at 127.0.0.1:{closed_port}: not running; start it with: sudo pigpiod"
    ]
    other = up(tmp_path, "--hal", "car", "--config", str(home / "configs" / "default.yaml"), env=env)
    assert other.returncode == 2
    assert error_lines(other.stderr) == [
        f"deepnncar up: pigpiod at localhost:{closed_port}: not running; start it with: sudo pigpiod"
    ]


def test_calibrate_writes_the_car_config_that_up_loads(tmp_path: Path, standin: PigpioStandin) -> None:
    home = project_home(tmp_path)
    env = private_env(tmp_path) | {"DEEPNNCAR_HOME": str(home)}
    answers = "\n".join(["15.3", "", "", "", "0.0", "", "", ""]) + "\n"  # a trim, then keep; no ESC arming hold
    done = subprocess.run(
        [sys.executable, "-m", "deepnncar.cli", "calibrate", "--dry-run"],
        input=answers,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    car_yaml = home / "configs" / "car.yaml"
    assert f"wrote {car_yaml} (validated)" in done.stdout
    assert "`deepnncar up --hal car` loads this file whenever no --config is given." in done.stdout
    assert load_config(car_yaml).actuation.neutral_steering_duty == 15.3
    camera = write_video(tmp_path / "cam.avi", 5)
    centre = (19, 100, 153_000)  # the calibrated steering centre, 15.3 %, in hardware_PWM millionths
    ran = up_until(
        tmp_path,
        lambda: centre in standin.hardware_pwm_calls(),
        "--hal",
        "car",
        "--quiet",
        *car_sets(standin.port, camera),
        env=env,
    )
    assert ran.returncode == 0, ran.stderr
    assert centre in standin.hardware_pwm_calls()  # the GPIO actor drove with the calibration
    assert error_lines(ran.stderr)[0] == f"deepnncar up: config {car_yaml}, actors' log {tmp_path / 'actors.log'}"
    assert f"config {car_yaml}" in ran.stdout
    assert json.loads((tmp_path / "r.json").read_text())["config"] == str(car_yaml)


# --- an actor's user error, in the supervisor ---------------------------------------------------------------------
def run_supervisor(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, **sets: object) -> tuple[dict, str]:
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    cfg = load_config(
        None,
        {
            "hal": "car",
            "run.strategy": "cv",
            "run.duration_s": 60,
            "car.pigpio_host": "127.0.0.1",
            "car.esc_arm_s": 0,
            **sets,
        },
    )
    errors = io.StringIO()
    log_path = tmp_path / "actors.log"
    with open(log_path, "ab") as log_file:
        report = Supervisor(cfg, log_file, None, log_path=log_path, errors_out=errors).run()
    return report, errors.getvalue()


def stops(report: dict) -> list[str]:
    return [e["actor"] for e in report["events"] if e["event"] == "stop"]


def test_pigpiod_down_inside_the_stack_stops_the_run_with_the_actors_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, closed_port: int
) -> None:
    """Without the check before start (the Supervisor alone): the GPIO or opto-coupler actor exits 2, is not
    restarted, its line is printed once and the run ends in well under its 60 s."""
    camera = write_video(tmp_path / "cam.avi", 2)
    report, errors = run_supervisor(
        tmp_path, monkeypatch, **{"car.pigpio_port": closed_port, "car.camera_source": str(camera)}
    )
    failure = report["failure"]
    assert failure is not None and failure["actor"] in ("gpio", "opto") and failure["code"] == 2
    line = f"deepnncar {failure['actor']}: pigpiod at 127.0.0.1:{closed_port}: not running; start it with: sudo pigpiod"
    assert failure["line"] == line
    printed = errors.splitlines()
    assert printed[0] == line
    # gpio and opto both talk to pigpiod: the other may fail in the same instant, and is told once too
    both = {
        f"deepnncar {actor}: pigpiod at 127.0.0.1:{closed_port}: not running; start it with: sudo pigpiod"
        for actor in ("gpio", "opto")
    }
    assert len(printed) == len(set(printed)) and set(printed) <= both
    assert report["actors"][failure["actor"]]["restarts"] == 0
    assert not any(e["event"] == "restart" for e in report["events"])
    assert report["duration_s"] < 60
    assert stops(report)[0] == "dma"
    assert report["log"] == str(tmp_path / "actors.log") and line in (tmp_path / "actors.log").read_text()


def test_missing_camera_inside_the_stack_goes_neutral_first_and_stops(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, standin: PigpioStandin
) -> None:
    missing = tmp_path / "unplugged.avi"
    report, errors = run_supervisor(
        tmp_path, monkeypatch, **{"car.pigpio_port": standin.port, "car.camera_source": str(missing)}
    )
    line = f"deepnncar camera: camera {missing}: cannot open: no such file or device"
    assert report["failure"] == {"actor": "camera", "code": 2, "line": line}
    assert errors.splitlines() == [line]
    assert report["actors"]["camera"]["restarts"] == 0
    order = stops(report)
    assert order[:2] == ["dma", "gpio"] and "camera" not in order  # stop deciding, neutral, then the rest
    calls = standin.hardware_pwm_calls()
    assert calls[-4:] == [(18, 100, NEUTRAL_HPWM), (19, 100, NEUTRAL_HPWM), (18, 0, 0), (19, 0, 0)]
    assert standin.pwm == {18: (0, 0), 19: (0, 0)}


def test_an_actors_user_error_after_the_checks_makes_up_exit_2(tmp_path: Path, standin: PigpioStandin) -> None:
    """pigpiod answers (the check passes) but refuses hardware PWM: the GPIO actor's line, the summary naming the log
    file, exit 2."""
    standin.fail_command(HP, PI_NOT_PERMITTED, p1=18)
    camera = write_video(tmp_path / "cam.avi", 5)
    done = up(tmp_path, "--hal", "car", "--duration", "60", *car_sets(standin.port, camera))
    assert done.returncode == 2, done.stderr
    gpio_lines = [ln for ln in error_lines(done.stderr) if ln.startswith("deepnncar gpio: ")]
    assert len(gpio_lines) == 1
    assert gpio_lines[0].startswith(f"deepnncar gpio: pigpiod at 127.0.0.1:{standin.port}: hardware_PWM on GPIO18/")
    assert "stopped: gpio exited with status 2" in done.stdout
    assert f"log {tmp_path / 'actors.log'}" in done.stdout
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["failure"]["actor"] == "gpio" and report["log"] == str(tmp_path / "actors.log")
    assert not list(tmp_path.glob("deepnncar-*")), "the failed run left its runtime directory"


# --- a crash that is not a user error ------------------------------------------------------------------------------
CRASH_SITE = '''
"""Test only: the opto-coupler actor raises at start (a bug, not a user error). Patched in every process of the
stack (the zygote included, so its forked actors inherit it): only the opto actor runs opto.main."""
import deepnncar.actors.opto as _opto


def _crash(ctx):
    raise RuntimeError("injected crash (test)")


_opto.main = _crash
'''


def test_a_crash_restarts_with_backoff_and_prints_its_last_line_once(tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(CRASH_SITE)
    env = private_env(tmp_path)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH", "")) if p)
    log = tmp_path / "actors.log"
    # a 4th crash in the log means the 3rd was reaped and restarted
    done = up_until(
        tmp_path,
        lambda: text_of(log).count("RuntimeError: injected crash (test)") >= 4,
        "--hal",
        "sim",
        "--quiet",
        env=env,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["failure"] is None
    exits = [e for e in report["events"] if e["event"] == "exit" and e["actor"] == "opto"]
    assert len(exits) >= 3 and all(e["code"] == 1 for e in exits)
    first, cap = 0.1, 5.0  # runtime.restart_backoff_s
    assert [e["restart_in_s"] for e in exits] == [min(cap, first * 2**i) for i in range(len(exits))]
    assert report["actors"]["opto"]["restarts"] >= len(exits) - 1
    told = [ln for ln in error_lines(done.stderr) if ln.startswith("deepnncar up: opto ")]
    assert told == [
        f"deepnncar up: opto exited with status 1: RuntimeError: injected crash (test); restarting "
        f"(log {tmp_path / 'actors.log'})"
    ]
    crashes = log.read_text().count("RuntimeError: injected crash (test)")
    assert len(exits) <= crashes <= len(exits) + 1  # the last one may have come after the stop
    assert not list(tmp_path.glob("deepnncar-*")), "a run stopped amid restarts left its runtime directory"


# --- the car's figures ---------------------------------------------------------------------------------------------
class Wheel:
    """Turns the stand-in's wheel: the GPIO tick follows real time and the opto-coupler pin pulses every period."""

    def __init__(self, standin: PigpioStandin, period_us: int = PULSE_PERIOD_US) -> None:
        self._standin = standin
        self._period_us = period_us
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._turn, daemon=True)

    def __enter__(self) -> Wheel:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2)

    def _turn(self) -> None:
        t0, tick0 = time.monotonic(), 1_000_000
        next_edge = tick0 + self._period_us
        while not self._stop.wait(0.005):
            tick = tick0 + int((time.monotonic() - t0) * 1e6)
            if tick >= next_edge:
                self._standin.emit_edge(TACHO_PIN, 1, next_edge)
                self._standin.emit_edge(TACHO_PIN, 0, next_edge + 1000)
                next_edge += self._period_us
            else:
                self._standin.set_tick(tick)


def test_car_status_and_report_use_the_measured_speed_and_temperature(tmp_path: Path, standin: PigpioStandin) -> None:
    camera = write_video(tmp_path / "cam.avi", 60)
    zone = tmp_path / "temp"
    zone.write_text("47500\n")  # sysfs thermal zone: milli-°C
    with Wheel(standin):
        done = up_until(
            tmp_path,
            lambda: "speed 0.50 m/s" in text_of(tmp_path / "up.stderr"),
            "--hal",
            "car",
            *car_sets(standin.port, camera, f"car.thermal_zone={zone}"),
            settle_s=3.0,
        )
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["mean_speed_source"] == "measured" and report["ground_truth_mean_speed_mps"] is None
    assert report["measured_speed_samples"] > 20
    assert report["mean_speed_mps"] == report["measured_mean_speed_mps"]
    assert 0.2 < report["mean_speed_mps"] <= 0.503 + 1e-3  # 0 until the opto actor has seen two pulses
    assert report["temperature_c"] == 47.5 and report["temperature_source"] == "measured"
    assert report["thermometer"] == str(zone)
    assert "speed 0.50 m/s" in done.stderr  # the status line
    assert "(measured)" in done.stdout and "temperature 47.5 °C (measured)" in done.stdout
    assert report["laps"] is None and report["out_of_track"] is None  # the car has no ground truth
    assert "laps, out-of-track, interventions: - (simulator ground truth only)" in done.stdout
    assert "laps" not in done.stderr  # nor does its status line
    assert f"log {tmp_path / 'actors.log'}" in done.stdout


# --- the parts, without a stack ------------------------------------------------------------------------------------
def test_pigpiod_probe_names_the_daemon_and_the_problem(standin: PigpioStandin, closed_port: int) -> None:
    from deepnncar.errors import UserError
    from deepnncar.hal.car.pigpio_link import probe_pigpiod

    probe_pigpiod("127.0.0.1", standin.port)  # listening: no error, and no command sent
    assert standin.commands() == []
    with pytest.raises(UserError, match=rf"^pigpiod at 127\.0\.0\.1:{closed_port}: not running; start it with"):
        probe_pigpiod("127.0.0.1", closed_port)
    with pytest.raises(UserError, match=r"^pigpiod at no-such-host\.invalid:8888: cannot resolve the host"):
        probe_pigpiod("no-such-host.invalid", 8888)


def test_what_the_terminal_is_told_about_an_ended_actor() -> None:
    from deepnncar.runtime.supervisor import why_it_ended

    assert why_it_ended(1, "ValueError: x", None) == "exited with status 1: ValueError: x"
    assert why_it_ended(0, "", None) == "exited with status 0: (no output)"
    assert why_it_ended(-signal.SIGKILL, "last", None) == "was killed by SIGKILL"
    assert why_it_ended(-signal.SIGKILL, "last", 2.0) == "sent no heartbeat for 2 s: killed"


def _msg(kind: str, **fields: object):
    from wire import make

    return make(kind, fields)


def _truth(t: float, distance: float, speed: float, temp: float):
    return _msg(
        "truth",
        time_s=t,
        distance_m=distance,
        speed_mps=speed,
        laps=0,
        out_of_track=0,
        interventions=0,
        temperature_c=temp,
        x=0.0,
        y=0.0,
        heading=0.0,
        s=0.0,
        lateral_offset_m=0.0,
        segment="straight",
    )


def test_run_stats_report_where_each_figure_came_from() -> None:
    from deepnncar.runtime.run_stats import RunStats

    car = RunStats(hal="car")
    for v in (0.0, 0.5, 0.5, 0.6):
        car.on_message(_msg("speed", speed_mps=v, t_measured=0.0), 0.0)
    car.on_temperature(None)  # no reading this time
    car.on_temperature(51.2)
    car.thermometer = "/sys/class/thermal/thermal_zone0/temp"
    fig = car.figures()
    assert fig["mean_speed_mps"] == pytest.approx(0.4) and fig["mean_speed_source"] == "measured"
    assert fig["ground_truth_mean_speed_mps"] is None and fig["measured_speed_samples"] == 4
    assert fig["temperature_c"] == 51.2 and fig["temperature_source"] == "measured"
    line = car.status_line(1.0, 0)
    assert "speed 0.60 m/s" in line and "51.2°C" in line and "laps" not in line
    assert car.report(1.0)["laps"] is None

    sim = RunStats(hal="sim")
    sim.on_message(_truth(0.0, 0.0, 0.0, 45.0), 0.0)
    sim.on_message(_truth(2.0, 0.6, 0.3, 45.5), 0.0)
    sim.on_message(_msg("speed", speed_mps=0.25, t_measured=0.0), 0.0)
    fig = sim.figures()
    assert fig["mean_speed_mps"] == pytest.approx(0.3) and fig["mean_speed_source"] == "ground truth"
    assert fig["measured_mean_speed_mps"] == 0.25 and fig["ground_truth_mean_speed_mps"] == pytest.approx(0.3)
    assert fig["temperature_c"] == 45.5 and fig["temperature_source"] == "ground truth"
    assert "speed 0.30 m/s (opto 0.25)" in sim.status_line(1.0, 0)
    assert RunStats(hal="car").figures()["temperature_source"] is None  # no sensor: no figure, no source
