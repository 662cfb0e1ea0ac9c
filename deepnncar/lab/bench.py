"""`deepnncar bench`: the runtime measured against its limits, every figure from one run so ratios hold on a noisy
machine. Multi-process runs of `deepnncar up` on the simulated HAL per strategy, the same pipeline run sequentially
in one process, one message hop, the stack's proportional memory, and the time to the first actuation."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psutil

from deepnncar.build import build_cycle, build_world
from deepnncar.config import Config
from deepnncar.cycle import Sample
from deepnncar.lab.evaluation import RunSpec, run_config
from deepnncar.stats import percentiles

PSS_SAMPLE_PERIOD_S = 1.0


def stack_pss_mb(root_pid: int) -> float:
    """Proportional set size of a process and all its children, MB (shared pages split among their users)."""
    try:
        root = psutil.Process(root_pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return 0.0
    total = 0
    for proc in procs:
        try:
            total += proc.memory_full_info().pss
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return total / 1e6


def run_up(strategy: str, duration_s: float, speed_mps: float, workdir: Path) -> dict[str, Any]:
    """One real `deepnncar up` on the simulated HAL; its report plus startup time and peak PSS."""
    report_path = workdir / f"up-{strategy}.json"
    cmd = [
        sys.executable, "-m", "deepnncar.cli", "up", "--hal", "sim", "--quiet", "--strategy", strategy,
        "--speed", str(speed_mps), "--duration", str(duration_s), "--report", str(report_path),
        "--log", str(workdir / f"up-{strategy}.log"),
    ]  # fmt: skip
    launched = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak_pss = 0.0
    while proc.poll() is None:
        peak_pss = max(peak_pss, stack_pss_mb(proc.pid))
        time.sleep(PSS_SAMPLE_PERIOD_S)
    if proc.returncode != 0:
        raise RuntimeError(f"deepnncar up --strategy {strategy} failed: {proc.stderr.read() if proc.stderr else ''}")
    report = json.loads(report_path.read_text())
    first = report.get("first_actuation_t")
    report["startup_s"] = None if first is None else first - launched
    report["pss_mb"] = peak_pss
    return report


def time_inprocess(cfg: Config, strategy: str, frames: int, speed_mps: float) -> dict[str, float | None]:
    """The same cycle, sequentially in one process, on frames of the simulated camera."""
    run_cfg = run_config(cfg, RunSpec(strategy, speed_mps, cfg.run.track, 1))
    cycle = build_cycle(run_cfg)
    world = build_world(run_cfg)
    world.apply_pwm(15.0, run_cfg.actuation.speed_to_duty(speed_mps))
    speed_pwm = run_cfg.actuation.speed_to_duty(speed_mps)
    times: list[float] = []
    for label in range(1, frames + 1):
        world.step(1 / 30)
        image = world.render()
        cycle.speed_pwm = speed_pwm  # every frame at the set speed
        t0 = time.perf_counter()
        cycle.step(label, Sample(speed_mps, image))
        times.append(time.perf_counter() - t0)
    return percentiles(times, 1000.0)


def run_bench(
    cfg: Config,
    strategies: list[str],
    duration_s: float,
    speed_mps: float,
    inprocess_frames: int,
    hop_messages: int,
    progress: Callable[[str], None],
) -> dict[str, Any]:
    from deepnncar.lab.hops import measure_hops

    result: dict[str, Any] = {"strategies": {}, "inprocess": {}, "machine": machine()}
    with tempfile.TemporaryDirectory(prefix="deepnncar-bench-") as tmp:
        for name in strategies:
            progress(f"up --strategy {name} for {duration_s:.0f} s")
            rep = run_up(name, duration_s, speed_mps, Path(tmp))
            result["strategies"][name] = {
                "pipeline_ms": rep["cycle_ms"],
                "frame_to_actuation_ms": rep["frame_to_actuation_ms"],
                "cycles": rep["cycles"],
                "camera_frames": rep["cycles"] + rep["frames_skipped"],
                "frames_skipped": rep["frames_skipped"],
                "missed_deadlines": rep["missed_deadlines"],
                "startup_s": rep["startup_s"],
                "pss_mb": rep["pss_mb"],
                "restarts": sum(a["restarts"] for a in rep["actors"].values()),
            }
            progress(f"in-process pipeline {name}, {inprocess_frames} frames")
            result["inprocess"][name] = {"pipeline_ms": time_inprocess(cfg, name, inprocess_frames, speed_mps)}
    progress(f"message hops, {hop_messages} of each")
    hops = measure_hops(hop_messages)
    result["hop_us"] = {
        "small": {"p50": hops["small"]["p50_us"], "p99": hops["small"]["p99_us"]},
        "image": {"p50": hops["image_320x240x3"]["p50_us"], "p99": hops["image_320x240x3"]["p99_us"]},
    }
    result.update(ratios(result))
    return result


def _p50(block: dict[str, Any], name: str) -> float | None:
    entry = block.get(name)
    return None if entry is None else entry["pipeline_ms"]["p50"]


def ratios(result: dict[str, Any]) -> dict[str, Any]:
    mp, ip = result["strategies"], result["inprocess"]
    dw, lec, dw_in = _p50(mp, "dw"), _p50(mp, "lec"), _p50(ip, "dw")
    stack: dict[str, Any] = mp.get("dw") or next(iter(mp.values()), {})
    return {
        "ratio_dw_over_lec": None if dw is None or not lec else dw / lec,
        "ratio_multiprocess_over_inprocess": None if dw is None or not dw_in else dw / dw_in,
        "pss_mb": stack.get("pss_mb"),
        "startup_s": stack.get("startup_s"),
    }


def machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "python": sys.version.split()[0]}


def format_bench(result: dict[str, Any]) -> str:
    def f(v: float | None, spec: str = ".1f") -> str:
        return "-" if v is None else format(v, spec)

    lines = [
        f"{'strategy':8} {'T_R p50':>8} {'p99':>7} {'in-proc p50':>11} {'f->a p50':>8} {'p99':>7} "
        f"{'cycles':>6} {'frames':>6} {'skipped':>7} {'missed':>6} {'PSS MB':>7} {'start s':>7}"
    ]
    for name, s in result["strategies"].items():
        ip = result["inprocess"].get(name, {}).get("pipeline_ms", {})
        lines.append(
            f"{name:8} {f(s['pipeline_ms']['p50']):>8} {f(s['pipeline_ms']['p99']):>7} {f(ip.get('p50')):>11} "
            f"{f(s['frame_to_actuation_ms']['p50']):>8} {f(s['frame_to_actuation_ms']['p99']):>7} "
            f"{s['cycles']:>6} {s['camera_frames']:>6} {s['frames_skipped']:>7} {s['missed_deadlines']:>6} "
            f"{f(s['pss_mb']):>7} {f(s['startup_s'], '.2f'):>7}"
        )
    h = result["hop_us"]
    lines += [
        f"hop small p50 {f(h['small']['p50'], '.0f')} µs p99 {f(h['small']['p99'], '.0f')} µs; "
        f"image p50 {f(h['image']['p50'], '.0f')} µs p99 {f(h['image']['p99'], '.0f')} µs",
        f"DW/LEC T_R {f(result['ratio_dw_over_lec'], '.2f')} (goal <= 1.10; paper RPi3 1.49)   "
        f"multi-process/in-process (DW) {f(result['ratio_multiprocess_over_inprocess'], '.2f')} (goal <= 1.15)",
        f"PSS of the stack {f(result['pss_mb'])} MB (goal <= 350)   first actuation {f(result['startup_s'], '.2f')} s "
        f"after launch (goal <= 3)   load average {' '.join(f'{x:.1f}' for x in result['machine']['load_avg'])}",
    ]
    return "\n".join(lines)
