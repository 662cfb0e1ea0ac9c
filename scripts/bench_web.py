"""The web dashboard's cost, printed as JSON (docs/web.md):

1. import PSS of the candidate servers (aiohttp; Starlette + uvicorn), each in a fresh interpreter, above a bare one;
2. the web actor on the running simulated stack: CPU per DMA cycle and PSS, without and with a connected headless
   Chromium, side by side in one run, beside the stack without the web actor.

    .venv/bin/python scripts/bench_web.py --out docs/web-bench.json [--phase-s 20]

Step 2 needs /usr/bin/chromium and playwright (dev extra); step 1 reports "not installed" for a missing library.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import psutil

from deepnncar.runtime.process_start import actor_name

IMPORTS = {"aiohttp": "import aiohttp.web", "starlette+uvicorn": "import starlette.applications, uvicorn"}
PSS_SNIPPET = "import psutil, sys; {imports}; print(psutil.Process().memory_full_info().pss)"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def import_pss(python: str, repeats: int = 3) -> dict[str, Any]:
    def pss(imports: str) -> float | None:
        out = subprocess.run([python, "-c", PSS_SNIPPET.format(imports=imports)], capture_output=True, text=True)
        return int(out.stdout) / 2**20 if out.returncode == 0 else None

    base = min(pss("pass") for _ in range(repeats))
    result: dict[str, Any] = {"python": python, "baseline_mb": round(base, 1)}
    for name, imports in IMPORTS.items():
        values = [pss(imports) for _ in range(repeats)]
        result[name] = "not installed" if None in values else {"import_pss_mb": round(min(values) - base, 1)}
    return result


SERVERS = {  # the least each library needs to serve one echoing WebSocket, as the dashboard does
    "aiohttp": """
import sys
from aiohttp import web
async def ws(request):
    w = web.WebSocketResponse()
    await w.prepare(request)
    async for m in w:
        await w.send_str(m.data)
    return w
app = web.Application()
app.router.add_get("/ws", ws)
web.run_app(app, host="127.0.0.1", port=int(sys.argv[1]), print=None, access_log=None)
""",
    "starlette+uvicorn": """
import sys
import uvicorn
from starlette.applications import Starlette
from starlette.routing import WebSocketRoute
async def ws(w):
    await w.accept()
    while True:
        await w.send_text(await w.receive_text())
app = Starlette(routes=[WebSocketRoute("/ws", ws)])
uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning")
""",
}


async def _echo(port: int, deadline: float) -> None:
    import asyncio

    import aiohttp

    while True:
        try:
            async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{port}/ws") as w:
                for _ in range(50):
                    await w.send_str("x")
                    await w.receive(timeout=10)
                return
        except aiohttp.ClientError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.3)


def serving_pss(python: str, repeats: int = 3) -> dict[str, Any]:
    """PSS of a process serving one WebSocket (after 50 echoes), per library; the smallest of `repeats`."""
    import asyncio

    out: dict[str, Any] = {}
    for name, code in SERVERS.items():
        values = []
        for _ in range(repeats):
            port = free_port()
            proc = subprocess.Popen([python, "-c", code, str(port)], stderr=subprocess.DEVNULL)
            try:
                asyncio.run(_echo(port, time.monotonic() + 60))
                values.append(psutil.Process(proc.pid).memory_full_info().pss / 2**20)
            except Exception as exc:  # a library that is not installed
                out[name] = f"failed: {type(exc).__name__}"
                break
            finally:
                proc.terminate()
                proc.wait()
        else:
            out[name] = {"serving_pss_mb": round(min(values), 1)}
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def actor_processes(up: psutil.Process) -> dict[str, psutil.Process]:
    found = {}
    for child in up.children(recursive=True):
        try:
            name = actor_name(child)  # forked by the zygote or spawned
        except psutil.Error:
            continue
        if name is not None:
            found[name] = child
    return found


def cpu_s(procs: dict[str, psutil.Process]) -> dict[str, float]:
    out = {}
    for name, p in procs.items():
        try:
            t = p.cpu_times()
            out[name] = t.user + t.system
        except psutil.Error:
            out[name] = float("nan")
    return out


def cycles(url: str) -> int:
    with urllib.request.urlopen(url + "api/state", timeout=5) as r:
        return int(json.loads(r.read())["cycles"])


def phase(procs: dict[str, psutil.Process], count_cycles: Any, seconds: float) -> dict[str, Any]:
    c0, t0 = count_cycles(), cpu_s(procs)
    time.sleep(seconds)
    c1, t1 = count_cycles(), cpu_s(procs)
    n = max(1, c1 - c0)
    per_cycle = {k: round(1000.0 * (t1[k] - t0[k]) / n, 3) for k in procs}
    pss = {}
    for k, p in procs.items():
        try:
            pss[k] = round(p.memory_full_info().pss / 2**20, 1)
        except psutil.Error:
            pss[k] = None
    return {
        "seconds": seconds,
        "cycles": c1 - c0,
        "cpu_ms_per_cycle": per_cycle,
        "stack_cpu_ms_per_cycle": round(sum(per_cycle.values()), 3),
        "pss_mb": pss,
    }


def start_stack(tmp: Path, port: int | None, seconds: float) -> subprocess.Popen[bytes]:
    cmd = [
        sys.executable,
        "-m",
        "deepnncar.cli",
        "up",
        "--hal",
        "sim",
        "--quiet",
        "--strategy",
        "cv",
        "--speed",
        "0.3",
        "--duration",
        str(seconds),
        "--log",
        str(tmp / "actors.log"),
        "--report",
        str(tmp / "r.json"),
    ]
    if port is not None:
        cmd += ["--web", f"127.0.0.1:{port}"]
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(tmp)
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait_for_actors(up: subprocess.Popen[bytes], names: set[str], timeout_s: float = 120.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        procs = actor_processes(psutil.Process(up.pid))
        if names <= set(procs):
            return procs
        time.sleep(0.5)
    raise RuntimeError(f"actors {names} did not start")


def stack_cost(phase_s: float) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        port = free_port()
        url = f"http://127.0.0.1:{port}/"
        up = start_stack(tmp, port, 6 * phase_s + 60)
        try:
            procs = wait_for_actors(up, {"web", "dma", "gpio"})
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:  # the cycle runs
                try:
                    if cycles(url) > 30:
                        break
                except OSError:
                    pass
                time.sleep(0.5)
            time.sleep(phase_s / 2)  # settle
            out["web_no_browser"] = phase(procs, lambda: cycles(url), phase_s)
            with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
                ctx = pw.chromium.launch_persistent_context(
                    profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS
                )
                page = ctx.new_page()
                page.goto(url)
                page.wait_for_function("window.dnc && window.dnc.frames > 5", timeout=60_000)
                time.sleep(phase_s / 4)
                frames0 = page.evaluate("dnc.frames")
                out["web_with_browser"] = phase(procs, lambda: cycles(url), phase_s)
                out["web_with_browser"]["frames_per_s_at_page"] = round(
                    (page.evaluate("dnc.frames") - frames0) / phase_s, 1
                )
                ctx.close()
        finally:
            up.terminate()
            up.wait(timeout=60)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        up = start_stack(tmp, None, phase_s * 2 + 60)
        try:
            procs = wait_for_actors(up, {"dma", "gpio"})
            time.sleep(phase_s)  # start-up and settle; no web actor here to ask for cycles: CPU per second
            t0 = cpu_s(procs)
            time.sleep(phase_s)
            t1 = cpu_s(procs)
            out["stack_without_web"] = {
                "seconds": phase_s,
                "actors": sorted(procs),
                "stack_cpu_s_per_s": round(sum(t1[k] - t0[k] for k in procs) / phase_s, 3),
            }
        finally:
            up.terminate()
            up.wait(timeout=60)
        report = json.loads((tmp / "r.json").read_text())  # SIGTERM ends the run with its report
        rate = report["cycles"] / max(1e-9, report["duration_s"] - (report["first_actuation_s"] or 0.0))
        no_web = out["stack_without_web"]
        no_web["cycles_per_s_whole_run"] = round(rate, 2)
        no_web["stack_cpu_ms_per_cycle_estimate"] = round(1000.0 * no_web["stack_cpu_s_per_s"] / rate, 3)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--phase-s", type=float, default=20.0)
    ap.add_argument(
        "--import-python",
        default=sys.executable,
        help="interpreter for the import figures (one with both servers installed)",
    )
    ap.add_argument("--imports-only", action="store_true")
    args = ap.parse_args()
    result: dict[str, Any] = {
        "command": " ".join(sys.argv),
        "load_average": os.getloadavg(),
        "import": import_pss(args.import_python),
        "serving": serving_pss(args.import_python),
    }
    if not args.imports_only:
        result["stack"] = stack_cost(args.phase_s)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
