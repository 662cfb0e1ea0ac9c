"""`deepnncar up`: run the actor stack on the simulated or the real car."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from deepnncar.commands.common import (
    add_config_options,
    check_writable_file,
    config_from_args,
    positive_float,
    positive_int,
    strategy_choices,
    write_json_atomic,
)

if TYPE_CHECKING:
    from deepnncar.config import Config
    from deepnncar.runtime.process_start import ProcessStarter

FLAGS = {
    "mode": "run.mode",
    "strategy": "run.strategy",
    "track": "run.track",
    "speed": "run.speed_mps",
    "laps": "run.laps",
    "cycles": "run.cycles",
    "duration": "run.duration_s",
    "link": "link.enabled",
    "listen": "link.bind",
    "keys": "link.keys_dir",
    "dataset": "link.dataset_dir",
    "camera": "car.camera_source",
    "hold_pipeline_time": "lockstep.hold_pipeline_time",
}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("up", help="run the actor stack (real time)")
    p.add_argument(
        "--mode",
        choices=("autonomous", "data-collection", "livestream"),
        help="operating mode at start (default: the config's run.mode, autonomous); the client can switch",
    )
    p.add_argument("--strategy", choices=strategy_choices())
    p.add_argument("--track", help="simulated track: a name in configs/tracks/ or a path")
    p.add_argument("--speed", type=positive_float, help="set speed, m/s")
    p.add_argument("--laps", type=positive_int, help="stop after N laps (simulated HAL)")
    p.add_argument("--duration", type=positive_float, help="stop after S seconds")
    p.add_argument("--cycles", type=positive_int, help="stop after N decision cycles (e.g. a 10,000-cycle soak)")
    p.add_argument("--report", type=Path, help="write the run's report as JSON")
    p.add_argument("--record", type=Path, help="log every labelled sample and traced cycle here (for replay)")
    p.add_argument("--log", type=Path, help="append the actors' logs here (default: a temporary file)")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--link", action="store_const", const=True, help="run the desk-client link in autonomous mode too")
    p.add_argument("--listen", help="link address tcp://HOST:PORT (commands P, telemetry P+1, frames P+2)")
    p.add_argument("--keys", help="link keys folder: car.key_secret + desk-clients/*.key (see docs/client.md)")
    p.add_argument("--dataset", help="data-collection mode records here (docs/dataset.md)")
    p.add_argument(
        "--web",
        nargs="?",
        const="",
        metavar="[HOST:]PORT",
        help="serve the web dashboard (default 127.0.0.1:8887; off loopback it needs the printed token)",
    )
    p.add_argument(
        "--camera",
        metavar="SOURCE",
        help="the car's camera: device index, /dev/videoN, a video file or a stream URL (car HAL only)",
    )
    p.add_argument(
        "--hold-pipeline-time",
        action="store_const",
        const=True,
        help="simulated HAL: hold each command until a T_R sampled from the real car's log has passed "
        "(docs/simulator.md)",
    )
    add_config_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from deepnncar.errors import UserError

    marks = {"up_t": time.monotonic()}  # start-up phases, in the report (docs/results.md, "Start-up")
    args.config = args.config or default_config(args.hal)
    cfg = config_from_args(args, FLAGS)
    if args.camera is not None and cfg.hal != "car":
        raise UserError("--camera", "only with --hal car (the simulated HAL renders its own camera view)")
    if cfg.lockstep.hold_pipeline_time and cfg.hal != "sim":
        raise UserError("--hold-pipeline-time", "only with the simulated HAL (--hal sim)")
    if cfg.hal == "car":
        from deepnncar.hal.car.preflight import check_pigpiod

        check_pigpiod(cfg.car)  # first and in this process: the commonest problem on a new car, told at once
    if (args.laps is not None or args.cycles is not None) and args.duration is None:  # run until they are done
        cfg = cfg.model_copy(update={"run": cfg.run.model_copy(update={"duration_s": None})})
    if args.web is not None or cfg.web.enabled:
        from deepnncar.web.params import page_url, prepare

        cfg = cfg.model_copy(update={"web": prepare(cfg.web, args.web)})
        print(f"web dashboard: {page_url(cfg.web)}", flush=True)  # the token is shown here, once
    from deepnncar.runtime.process_start import open_starter
    from deepnncar.runtime.supervisor import Supervisor  # noqa: F401 (loaded before the zygote forks: shared with it)

    # forked from this process by the check of the run's files, its first request, the zygote then loads the actors'
    # modules while the check runs (docs/architecture.md, "Process start")
    starter = open_starter(cfg, launch=False)
    try:
        return _checked_run(args, cfg, starter, marks)
    finally:
        starter.close()


def _checked_run(args: argparse.Namespace, cfg: Config, starter: ProcessStarter, marks: dict[str, float]) -> int:
    from deepnncar.errors import EXIT_USER_ERROR

    check_files(cfg, starter)
    marks["checked_t"] = time.monotonic()
    if cfg.rm.enabled and cfg.rm.fog_devices:
        from deepnncar.resources.fog_link import check_car_keys

        check_car_keys(Path(cfg.rm.keys_dir), list(cfg.rm.fog_devices))  # missing keys: one line, before any actor
    if args.report is not None:
        check_writable_file(args.report)
    from deepnncar.run_log import RunRecorder  # (after the checks: a failing start stays quick)
    from deepnncar.runtime.supervisor import Supervisor

    log_path = args.log or Path(tempfile.gettempdir()) / "deepnncar-up.log"
    if cfg.hal == "car":  # where to look, before the status line takes over
        print(f"deepnncar up: config {args.config}, actors' log {log_path}", file=sys.stderr)
    recorder = RunRecorder(args.record) if args.record is not None else None
    try:
        with open(log_path, "ab") as log_file:
            supervisor = Supervisor(
                cfg,
                log_file,
                None if args.quiet else sys.stderr,
                recorder,
                log_path=log_path,
                starter=starter,
                startup_marks=marks,
            )
            report = supervisor.run()
    finally:
        if recorder is not None:
            recorder.close()
    report["config"] = str(args.config)
    print(summary(report))
    if args.report is not None:
        write_json_atomic(args.report, report)
    return EXIT_USER_ERROR if report["failure"] is not None else 0


def default_config(hal: str | None) -> Path:
    """configs/default.yaml; for `--hal car`, the calibrated configs/car.yaml when `deepnncar calibrate` wrote one."""
    from deepnncar import paths

    car = paths.car_config_path()
    return car if hal == "car" and car.exists() else paths.configs_dir() / "default.yaml"


def fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def check_files(cfg: Config, starter: ProcessStarter) -> None:
    """A bad track, model or Q-table, or no camera, fails here, in one line, not inside an actor. The check runs in a
    short-lived child of the process start (forked from the zygote, whose libraries are loaded already), so SciPy,
    onnxruntime and the Q-table do not stay resident in the supervisor for the whole drive
    (deepnncar/runtime/preflight.py)."""
    from deepnncar.errors import UserError

    problem = starter.check(cfg.model_dump_json())
    if problem is not None:
        where, _, what = problem.partition(": ")
        raise UserError(where, what)


def summary(report: dict) -> str:
    c = report["cycle_ms"]
    f2a = report["frame_to_actuation_ms"]
    lines = [
        f"strategy {report['strategy']} on {report['track']} ({report['hal']}), {report['duration_s']:.1f} s",
        track_line(report),
        f"  mean speed {speed_text(report)}   cycles {report['cycles']}   "
        f"missed deadlines {report['missed_deadlines']}",
        f"  T_R p50 {fmt(c['p50'])} ms  p99 {fmt(c['p99'])} ms   frame->actuation p50 {fmt(f2a['p50'])} ms",
        "  actors: " + json.dumps({k: v["restarts"] for k, v in report["actors"].items()}) + " restarts",
    ]
    if report.get("temperature_c") is not None:
        lines.append(f"  temperature {report['temperature_c']:.1f} °C ({report['temperature_source']})")
    off = report.get("offload") or {}
    if off.get("events") or off.get("v_max_mps_last") is not None:  # resource manager on
        vmax, t_r = off.get("v_max_mps_last"), off.get("pipeline_time_s_last")
        vmax_text = "-" if vmax is None else f"{vmax:.3f}"
        t_r_text = "-" if t_r is None else f"{t_r * 1000:.1f}"
        lines.append(
            f"  RM: {len(off['events'])} offload events, nu_MAX {vmax_text} m/s (T_R p90 {t_r_text} ms); "
            "RL served by " + ", ".join(f"{r['host']}[{r['pid']}] x{r['cycles']}" for r in off["served_by"][-4:])
        )
    failure = report.get("failure")
    if failure is not None:
        lines.append(
            f"  stopped: {failure['actor']} exited with status {failure['code']} (a user error; its line is above)"
        )
    lines.append(f"  config {report.get('config', '-')}   log {report.get('log') or '-'}")
    return "\n".join(lines)


def track_line(report: dict) -> str:
    if report["laps"] is None:
        return "  laps, out-of-track, interventions: - (simulator ground truth only)"
    return f"  laps {report['laps']}   out-of-track {report['out_of_track']}   interventions {report['interventions']}"


def speed_text(report: dict) -> str:
    """The mean speed with its source; in the simulator the opto-coupler's measured mean beside the ground truth."""
    text = f"{report['mean_speed_mps']:.3f} m/s ({report['mean_speed_source']})"
    measured = report.get("measured_mean_speed_mps")
    if report.get("mean_speed_source") != "measured" and measured is not None:
        text += f", {measured:.3f} m/s measured"
    return text
