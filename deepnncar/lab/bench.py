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

import numpy as np
import psutil

from deepnncar.build import build_cycle, build_world, load_lec
from deepnncar.config import Config
from deepnncar.cycle import Sample
from deepnncar.lab.evaluation import RunSpec, run_config
from deepnncar.stats import percentiles

SAMPLE_PERIOD_S = 1.0  # PSS and CPU of every process of the stack, this often
WARM_S = 2.0  # CPU is counted from this long after the first actuation (start-up excluded)
PEER_CYCLES = 600
START_METHODS = ("zygote", "spawn")
PI3_LEC_MS = 87.0  # mean T_R of the LEC alone on the Pi 3, measured on the real DeepNNCar (data/real-car/pipeline.csv)
PI3_CORES = 4


def stack_pss_mb(root_pid: int) -> float:
    """Proportional set size of a process and all its children, MB (shared pages split among their users)."""
    return sum(pss for _pid, pss in _tree_pss(root_pid))


def _tree(root_pid: int) -> list[psutil.Process]:
    try:
        root = psutil.Process(root_pid)
        return [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _tree_pss(root_pid: int) -> list[tuple[int, float]]:
    out = []
    for proc in _tree(root_pid):
        try:
            out.append((proc.pid, proc.memory_full_info().pss / 1e6))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return out


class CpuSampler:
    """User + system CPU seconds of every process under a root, sampled with the time (all threads counted)."""

    def __init__(self) -> None:
        self.samples: dict[int, list[tuple[float, float]]] = {}
        self._procs: dict[int, psutil.Process] = {}

    def sample(self, root_pid: int) -> None:
        now = time.monotonic()
        for proc in _tree(root_pid):
            known = self._procs.setdefault(proc.pid, proc)
            try:
                t = known.cpu_times()
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
            self.samples.setdefault(proc.pid, []).append((now, t.user + t.system))

    def rate(self, pid: int, t0: float, t1: float) -> float | None:
        """CPU seconds per second of one process between the first sample at or after t0 and the last at or
        before t1; None if it has fewer than two samples there."""
        inside = [s for s in self.samples.get(pid, []) if t0 <= s[0] <= t1]
        if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
            return None
        return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


STARTUP_ORDER = (
    ("process_t", "interpreter started"),
    ("up_t", "`up` imported"),
    ("zygote_launched_t", "zygote launched"),
    ("zygote_ready_t", "zygote preloaded"),
    ("checked_t", "run's files checked"),
    ("supervisor_t", "supervisor loop"),
)
FIRST_CYCLE = (
    ("first_capture_t", "first frame captured"),
    ("first_sample_t", "first sample"),
    ("first_command_t", "first command sent"),
    ("first_actuation_t", "first actuation"),
)


def startup_phases(marks: dict[str, Any], launched: float) -> dict[str, Any]:
    """Seconds from launch to the end of each start-up phase (the report's `startup_t`, CLOCK_MONOTONIC): `up`'s
    own steps, each actor started and ready (its first heartbeat), then the first cycle."""

    def since(t: float | None) -> float | None:
        return None if t is None else round(t - launched, 3)

    out: dict[str, Any] = {key: since(marks.get(key)) for key, _ in (*STARTUP_ORDER, *FIRST_CYCLE)}
    out["actor_started"] = {n: since(t) for n, t in (marks.get("actor_started_t") or {}).items()}
    out["actor_ready"] = {n: since(t) for n, t in (marks.get("actor_ready_t") or {}).items()}
    return out


def format_startup(phases: dict[str, Any]) -> str:
    """One line: each phase's end, seconds after launch."""

    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    head = [f"{label} {f(phases.get(key))}" for key, label in STARTUP_ORDER]
    ready = phases.get("actor_ready") or {}
    started = phases.get("actor_started") or {}
    actors = ", ".join(f"{n} {f(started.get(n))}->{f(t)}" for n, t in sorted(ready.items(), key=lambda kv: kv[1] or 0))
    tail = [f"{label} {f(phases.get(key))}" for key, label in FIRST_CYCLE]
    return " | ".join([*head, f"actors started->ready: {actors}", *tail])


def format_frame_path(path: dict[str, Any]) -> str:
    """One line: the p50 of each leg of a frame's path (the run report's `frame_path_ms`; legs with no samples are
    left out, e.g. the LEC's in a cv run). The legs overlap where the controllers run in parallel, so they do not
    add up to frame->actuation."""
    legs = [(k, v.get("p50")) for k, v in path.items() if isinstance(v, dict) and v.get("p50") is not None]
    return ", ".join(f"{k.replace('_', ' ')} {v:.2f}" for k, v in legs) or "-"


def actor_names(report: dict[str, Any]) -> dict[int, str]:
    names = {int(pid): name for name, a in report["actors"].items() for pid in a["pids"]}
    names[int(report["supervisor_pid"])] = "supervisor"
    zygote = (report.get("process_start") or {}).get("zygote_pid")
    if zygote is not None:
        names[int(zygote)] = "zygote"
    return names


def cpu_per_cycle(report: dict[str, Any], sampler: CpuSampler, duration_s: float) -> dict[str, Any]:
    """CPU ms per cycle per actor and for the whole stack (the world excluded), over the steady window: from
    WARM_S after the first actuation to the end of the run's loop. Cycles in the window at the run's cycle rate."""
    first = report.get("first_actuation_t")
    if first is None or not report["cycles"]:
        return {"actors_ms": {}, "stack_ms": None, "window_s": 0.0}
    started = first - report["first_actuation_s"]
    end = started + duration_s
    cycle_rate = report["cycles"] / max(1e-9, end - first)
    t0, t1 = first + WARM_S, end
    per_actor: dict[str, float] = {}
    for pid, name in {**{p: "other" for p in sampler.samples}, **actor_names(report)}.items():
        rate = sampler.rate(pid, t0, t1)
        if rate is not None:
            per_actor[name] = per_actor.get(name, 0.0) + 1000.0 * rate / cycle_rate
    stack = sum(v for k, v in per_actor.items() if k != "world")
    return {
        "actors_ms": dict(sorted(per_actor.items(), key=lambda kv: -kv[1])),
        "stack_ms": stack,
        "window_s": t1 - t0,
        "cycle_rate_hz": cycle_rate,
    }


def run_up(
    strategy: str, duration_s: float, speed_mps: float, workdir: Path, start: str = "zygote", sets: tuple[str, ...] = ()
) -> dict[str, Any]:
    """One real `deepnncar up` on the simulated HAL; its report plus start-up time, peak PSS and CPU per cycle.
    `sets`: more `--set KEY=VALUE` overrides."""
    tag = "-".join([strategy, start, *sets]).replace("/", "_")
    report_path = workdir / f"up-{tag}.json"
    cmd = [
        sys.executable, "-m", "deepnncar.cli", "up", "--hal", "sim", "--quiet", "--strategy", strategy,
        "--speed", str(speed_mps), "--duration", str(duration_s), "--report", str(report_path),
        "--log", str(workdir / f"up-{tag}.log"), "--set", f"runtime.process_start={start}",
        *(a for kv in sets for a in ("--set", kv)),
    ]  # fmt: skip
    launched = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sampler = CpuSampler()
    peak_pss, peak_by_pid = 0.0, {}
    while proc.poll() is None:
        sampler.sample(proc.pid)
        tree = _tree_pss(proc.pid)
        total = sum(p for _pid, p in tree)
        if total > peak_pss:
            peak_pss, peak_by_pid = total, dict(tree)
        time.sleep(SAMPLE_PERIOD_S)
    if proc.returncode != 0:
        raise RuntimeError(f"deepnncar up --strategy {strategy} failed: {proc.stderr.read() if proc.stderr else ''}")
    report = json.loads(report_path.read_text())
    first = report.get("first_actuation_t")
    report["startup_s"] = None if first is None else first - launched
    report["startup_phases_s"] = startup_phases(report.get("startup_t") or {}, launched)
    names = actor_names(report)
    report["pss_mb"] = peak_pss
    report["pss_by_actor_mb"] = {names.get(pid, "other"): mb for pid, mb in peak_by_pid.items()}
    report["pss_without_world_mb"] = sum(mb for pid, mb in peak_by_pid.items() if names.get(pid) != "world")
    report["cpu"] = cpu_per_cycle(report, sampler, duration_s)
    return report


def render_frames(cfg: Config, strategy: str, frames: int, speed_mps: float) -> list[Any]:
    """Frames of the simulated camera at the set speed, rendered once so every timing below runs on the same ones."""
    run_cfg = run_config(cfg, RunSpec(strategy, speed_mps, cfg.run.track, 1))
    world = build_world(run_cfg)
    world.apply_pwm(15.0, run_cfg.actuation.speed_to_duty(speed_mps))
    images = []
    for _ in range(frames):
        world.step(1 / 30)
        images.append(world.render())
    return images


def time_inprocess(cfg: Config, strategy: str, images: list[Any], speed_mps: float) -> dict[str, Any]:
    """The same cycle, sequentially in one process, on the same frames: wall time and CPU per cycle."""
    run_cfg = run_config(cfg, RunSpec(strategy, speed_mps, cfg.run.track, 1))
    cycle = build_cycle(run_cfg)
    speed_pwm = run_cfg.actuation.speed_to_duty(speed_mps)
    times: list[float] = []
    cpu0 = time.process_time()
    for label, image in enumerate(images, start=1):
        cycle.speed_pwm = speed_pwm  # every frame at the set speed
        t0 = time.perf_counter()
        cycle.step(label, Sample(speed_mps, image))
        times.append(time.perf_counter() - t0)
    cpu_ms = 1000.0 * (time.process_time() - cpu0) / len(images)
    return {"pipeline_ms": percentiles(times, 1000.0), "cpu_ms": cpu_ms}


def run_peer(frames_path: Path, with_lec: bool, cycles: int) -> dict[str, Any]:
    """The single-process 30 Hz loop (deepnncar.lab.peer_loop) in its own interpreter, start-up included."""
    cmd = [sys.executable, "-m", "deepnncar.lab.peer_loop", "--frames", str(frames_path), "--cycles", str(cycles)]
    launched = time.monotonic()
    out = subprocess.run([*cmd, *(["--lec"] if with_lec else [])], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["startup_s"] = result["first_actuation_t"] - launched
    return result


def lec_inference_ms(cfg: Config, images: list[Any], speed_mps: float) -> float:
    """The LEC's inference p50 on this machine (one thread), for the Pi 3 estimate."""
    lec = load_lec(cfg)
    pwm = cfg.actuation.speed_to_duty(speed_mps)
    times = []
    for image in images:
        t0 = time.perf_counter()
        lec.predict(image, pwm)
        times.append(time.perf_counter() - t0)
    return float(percentiles(times, 1000.0)["p50"] or 0.0)


def _up_entry(rep: dict[str, Any]) -> dict[str, Any]:
    return {
        "pipeline_ms": rep["cycle_ms"],
        "frame_to_actuation_ms": rep["frame_to_actuation_ms"],
        "frame_path_ms": rep.get("frame_path_ms", {}),
        "cycles": rep["cycles"],
        "camera_frames": rep["cycles"] + rep["frames_skipped"],
        "frames_skipped": rep["frames_skipped"],
        "missed_deadlines": rep["missed_deadlines"],
        "startup_s": rep["startup_s"],
        "startup_phases_s": rep["startup_phases_s"],
        "pss_mb": rep["pss_mb"],
        "pss_without_world_mb": rep["pss_without_world_mb"],
        "pss_by_actor_mb": rep["pss_by_actor_mb"],
        "cpu_ms": rep["cpu"],
        "restarts": sum(a["restarts"] for a in rep["actors"].values()),
        "load_avg_after": os.getloadavg(),
    }


def run_bench(
    cfg: Config,
    strategies: list[str],
    duration_s: float,
    speed_mps: float,
    inprocess_frames: int,
    hop_messages: int,
    progress: Callable[[str], None],
    starts: tuple[str, ...] = START_METHODS,
) -> dict[str, Any]:
    from deepnncar.lab.hops import measure_hops

    result: dict[str, Any] = {"process_start": {s: {} for s in starts}, "inprocess": {}, "machine": machine()}
    with tempfile.TemporaryDirectory(prefix="deepnncar-bench-") as tmp:
        progress(f"rendering {inprocess_frames} frames")
        images = render_frames(cfg, strategies[0], inprocess_frames, speed_mps)
        for name in strategies:
            for start in starts:  # alternately, so both process starts see the same load
                progress(f"up --strategy {name} ({start}) for {duration_s:.0f} s")
                rep = run_up(name, duration_s, speed_mps, Path(tmp), start)
                result["process_start"][start][name] = _up_entry(rep)
            progress(f"in-process pipeline {name}, {inprocess_frames} frames")
            result["inprocess"][name] = time_inprocess(cfg, name, images, speed_mps)
        frames_path = Path(tmp) / "frames.npy"
        np.save(frames_path, np.stack(images), allow_pickle=False)
        result["peer"] = {}
        for label, with_lec in (("cv", False), ("cv+lec", True)):
            progress(f"single-process peer loop ({label}), {PEER_CYCLES} cycles at 30 Hz")
            result["peer"][label] = run_peer(frames_path, with_lec, PEER_CYCLES)
        result["lec_inference_ms"] = lec_inference_ms(cfg, images, speed_mps)
    result["strategies"] = result["process_start"][starts[0]]
    progress(f"message hops, {hop_messages} of each")
    hops = measure_hops(hop_messages)
    result["hop_us"] = {
        "small": {"p50": hops["small"]["p50_us"], "p99": hops["small"]["p99_us"]},
        "image": {"p50": hops["image_320x240x3"]["p50_us"], "p99": hops["image_320x240x3"]["p99_us"]},
    }
    result["machine"]["load_avg_end"] = os.getloadavg()
    result.update(ratios(result))
    result["pi3_estimate"] = pi3_estimate(result)
    return result


def _p50(block: dict[str, Any], name: str) -> float | None:
    entry = block.get(name)
    return None if entry is None else entry["pipeline_ms"]["p50"]


def _div(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else a / b


def ratios(result: dict[str, Any]) -> dict[str, Any]:
    mp, ip = result["strategies"], result["inprocess"]
    dw, lec, dw_in = _p50(mp, "dw"), _p50(mp, "lec"), _p50(ip, "dw")
    stack: dict[str, Any] = mp.get("dw") or next(iter(mp.values()), {})
    cpu = {
        name: {
            "stack_ms": s["cpu_ms"]["stack_ms"],
            "inprocess_ms": ip[name]["cpu_ms"],
            "ratio": _div(s["cpu_ms"]["stack_ms"], ip[name]["cpu_ms"]),
        }
        for name, s in mp.items()
        if name in ip
    }
    return {
        "ratio_dw_over_lec": _div(dw, lec),
        "ratio_multiprocess_over_inprocess": _div(dw, dw_in),
        "cpu_ratio": cpu,
        "pss_mb": stack.get("pss_mb"),
        "startup_s": stack.get("startup_s"),
    }


def pi3_estimate(result: dict[str, Any]) -> dict[str, Any]:
    """The stack's CPU share of a Pi 3, scaled from this machine by one per-core speed ratio: the LEC's
    single-threaded inference p50 here against the LEC-alone cycle on the real car (87 ms, docs/results.md). The
    real car's cycle held more than the inference (capture, its own plumbing, its Keras model), which makes the
    ratio, and so the estimate, high rather than low; Python plumbing on the Pi's in-order Cortex-A53 may scale worse
    than onnxruntime's kernels, which pulls the other way. docs/results.md says how it was made."""
    here = result.get("lec_inference_ms")
    if not here:
        return {}
    slowdown = PI3_LEC_MS / here
    out: dict[str, Any] = {"lec_ms_here": here, "lec_ms_pi3": PI3_LEC_MS, "per_core_slowdown": slowdown}
    for name, s in result["strategies"].items():
        stack = s["cpu_ms"]["stack_ms"]
        rate = s["cpu_ms"].get("cycle_rate_hz") or 30.0
        if stack is None:
            continue
        pi_ms = stack * slowdown
        out[name] = {
            "stack_ms_per_cycle_pi3": pi_ms,
            "cores_busy_at_30hz": pi_ms * 30.0 / 1000.0,
            "share_of_4_cores_at_30hz": pi_ms * 30.0 / 1000.0 / PI3_CORES,
            "cycle_rate_here_hz": rate,
        }
    return out


def machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "python": sys.version.split()[0]}


def format_bench(result: dict[str, Any]) -> str:
    def f(v: float | None, spec: str = ".1f") -> str:
        return "-" if v is None else format(v, spec)

    lines = [
        f"{'strategy':8} {'start':6} {'T_R p50':>7} {'p99':>6} {'in-proc':>7} {'f->a p50':>8} {'p99':>6} "
        f"{'cycles':>6} {'skip':>4} {'miss':>4} {'PSS MB':>6} {'-world':>6} {'start s':>7} {'CPU ms':>6} "
        f"{'in-proc':>7} {'ratio':>5}"
    ]
    for start, block in result["process_start"].items():
        for name, s in block.items():
            ip = result["inprocess"].get(name, {})
            cpu = s["cpu_ms"]["stack_ms"]
            lines.append(
                f"{name:8} {start:6} {f(s['pipeline_ms']['p50']):>7} {f(s['pipeline_ms']['p99']):>6} "
                f"{f(ip.get('pipeline_ms', {}).get('p50')):>7} {f(s['frame_to_actuation_ms']['p50']):>8} "
                f"{f(s['frame_to_actuation_ms']['p99']):>6} {s['cycles']:>6} {s['frames_skipped']:>4} "
                f"{s['missed_deadlines']:>4} {f(s['pss_mb'], '.0f'):>6} {f(s['pss_without_world_mb'], '.0f'):>6} "
                f"{f(s['startup_s'], '.2f'):>7} {f(cpu):>6} {f(ip.get('cpu_ms')):>7} "
                f"{f(_div(cpu, ip.get('cpu_ms'))):>5}"
            )
    for start, block in result["process_start"].items():
        for name, s in block.items():
            per = ", ".join(f"{k} {v:.2f}" for k, v in s["cpu_ms"]["actors_ms"].items())
            lines.append(f"CPU ms/cycle {name} ({start}): {per}")
    for start, block in result["process_start"].items():
        for name, s in block.items():
            lines.append(f"frame path p50 ms {name} ({start}): {format_frame_path(s.get('frame_path_ms') or {})}")
    for start, block in result["process_start"].items():
        for name, s in block.items():
            lines.append(f"start-up {name} ({start}), s after launch: {format_startup(s['startup_phases_s'])}")
    for label, p in result.get("peer", {}).items():
        lines.append(
            f"peer loop ({label}, one process, 30 Hz): CPU {f(p['cpu_ms_per_cycle'])} ms/cycle, f->a p50 "
            f"{f(p['frame_to_actuation_ms']['p50'])} ms, PSS {f(p['pss_mb'], '.0f')} MB, first actuation "
            f"{f(p['startup_s'], '.2f')} s"
        )
    h = result["hop_us"]
    dw_in = result["inprocess"].get("dw", {}).get("pipeline_ms", {}).get("p50")
    lines += [
        f"hop small p50 {f(h['small']['p50'], '.0f')} µs p99 {f(h['small']['p99'], '.0f')} µs; "
        f"image p50 {f(h['image']['p50'], '.0f')} µs p99 {f(h['image']['p99'], '.0f')} µs",
        f"DW/LEC T_R {f(result['ratio_dw_over_lec'], '.2f')} (goal <= 1.10; paper RPi3 1.49)   "
        f"multi-process/in-process (DW) {f(result['ratio_multiprocess_over_inprocess'], '.2f')} (goal <= 1.5)",
        "CPU stack/in-process: "
        + ", ".join(f"{k} {f(v['ratio'])}" for k, v in result["cpu_ratio"].items())
        + " (goal dw <= 2, cv <= 3)",
        f"PSS of the stack {f(result['pss_mb'])} MB (goal <= 250 with the world)   first actuation "
        f"{f(result['startup_s'], '.2f')} s after launch (goal <= 1.5)   f->a goal: <= in-process T_R + 2 ms "
        f"(dw {f(None if dw_in is None else dw_in + 2)} ms)",
        f"LEC inference here {f(result.get('lec_inference_ms'), '.2f')} ms p50; Pi 3 estimate: "
        + ", ".join(
            f"{k} {v['stack_ms_per_cycle_pi3']:.0f} ms/cycle = {100 * v['share_of_4_cores_at_30hz']:.0f}% of 4 cores"
            for k, v in result.get("pi3_estimate", {}).items()
            if isinstance(v, dict)
        ),
        f"load average start {' '.join(f'{x:.1f}' for x in result['machine']['load_avg'])}, end "
        f"{' '.join(f'{x:.1f}' for x in result['machine'].get('load_avg_end', ()))}",
    ]
    return "\n".join(lines)
