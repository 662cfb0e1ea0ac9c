"""The web dashboard in a real browser: Debian's Chromium, headless, driven by Playwright, against the simulated
stack (`deepnncar up --web`). No browser download: the tests skip, saying why, where /usr/bin/chromium is missing
(.ci/run installs it from Debian).

One stack for the module, started in autonomous mode; the tests run in file order: frames arrive and change,
telemetry updates and the page is screenshotted; the e-stop button makes the DMA stop the car, and the stop holds;
a second browser only watches; a keyboard-driven lap in data-collection mode records a dataset; a page that goes
silent makes the DMA stop the car, and the stop holds. Judged on the order of GPIO's own record, not on wall-clock
bounds (stack_helpers.stop_that_held): the time bounds are tested on a fake clock in tests/test_lease.py and
tests/test_client_controls.py.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from stack_helpers import private_env, record_actuations, stop_that_held, stop_up, up_command, wait_for_stops

from deepnncar.lec.dataset import read_dataset
from deepnncar.messaging.curve import generate_keypair

CHROMIUM = Path(os.environ.get("DEEPNNCAR_CHROMIUM", "/usr/bin/chromium"))
playwright_sync = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (dev extra)")
pytestmark = [
    pytest.mark.stack,
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no browser at {CHROMIUM}: apt-get install chromium"),
]
GUARD_S = 90.0  # bounds a broken test only
NEUTRAL = 15.0
REPO = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_port_triple() -> int:
    """A port P with P, P+1, P+2 free (the desk link's command, telemetry and frames)."""
    for _ in range(50):
        port = free_port()
        try:
            for q in (port, port + 1, port + 2):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", q))
            return port
        except OSError:
            continue
    raise RuntimeError("no free port triple")


@dataclass
class Stack:
    url: str
    runtime_dir: Path
    dataset: Path
    tmp: Path
    desk: str
    keys: Path
    actuations: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def since(self, t: float) -> list[tuple[float, dict[str, Any]]]:
        with self.lock:
            return [(t_recv, f) for t_recv, f in self.actuations if t_recv >= t]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    tmp = tmp_path_factory.mktemp("web")
    port = free_port()
    dataset = tmp / "drive"
    keys = tmp / "keys"  # the desk link too: one lease for desk clients and browsers
    generate_keypair(keys, "car")
    generate_keypair(keys, "desk")
    (keys / "desk-clients").mkdir()
    (keys / "desk-clients" / "desk.key").write_bytes((keys / "desk.key").read_bytes())
    desk = f"tcp://127.0.0.1:{free_port_triple()}"
    up = subprocess.Popen(
        up_command(
            tmp,
            "--mode",
            "autonomous",
            "--strategy",
            "cv",
            "--speed",
            "0.3",
            "--duration",
            "400",
            "--web",
            f"127.0.0.1:{port}",
            "--dataset",
            str(dataset),
            "--listen",
            desk,
            "--keys",
            str(keys),
        ),
        env=private_env(tmp),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + GUARD_S
    runtime = None
    while runtime is None and time.monotonic() < deadline and up.poll() is None:
        found = [p for p in tmp.glob("deepnncar-*") if (p / "gpio.actuation.sock").exists()]
        runtime = found[0] if found else None
        time.sleep(0.1)
    assert runtime is not None, "the stack did not start"
    _wait_for_http(f"http://127.0.0.1:{port}/api/state", deadline)
    s = Stack(f"http://127.0.0.1:{port}/", runtime, dataset, tmp, desk, keys)
    stop = threading.Event()
    # wall clock, which the page's Date.now() shares: latencies start when the page sends, not at Playwright's click
    watcher = threading.Thread(
        target=record_actuations, args=(s.runtime_dir, s.actuations, s.lock, stop, time.time), daemon=True
    )
    watcher.start()
    yield s
    stop.set()
    watcher.join(timeout=5)
    stop_up(up)


def _wait_for_http(url: str, deadline: float) -> None:
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"the dashboard did not answer on {url}")


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One headless Chromium; every page gets a context of its own (a fresh profile, its own window, so a second
    page is not a background tab whose timers the browser slows down)."""
    with playwright_sync.sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


def wait_for(page: Any, expression: str, timeout_s: float = GUARD_S) -> Any:
    """Poll a JS expression in the page until it is truthy; its value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = page.evaluate(expression)
        if value:
            return value
        time.sleep(0.1)
    state = page.evaluate("dnc.telemetry && [dnc.telemetry.mode, dnc.telemetry.driver, dnc.telemetry.reason]")
    raise AssertionError(f"timed out waiting for {expression} (mode, driver, reason: {state})")


def wait_until_driving(stack: Stack) -> None:
    """Until GPIO applied a throttle above neutral within the last 0.3 s."""
    deadline = time.monotonic() + GUARD_S
    while not any(f["throttle_duty"] > NEUTRAL for _, f in stack.since(time.time() - 0.3)):
        assert time.monotonic() < deadline, "the car never drove"
        time.sleep(0.05)


def camera_digest(page: Any) -> str:
    data = page.evaluate("document.getElementById('camera').toDataURL('image/png')")
    return hashlib.sha256(data.encode()).hexdigest()


def open_page(browser: Any, stack: Stack) -> Any:
    page = browser.new_context(viewport={"width": 1320, "height": 1000}).new_page()
    page.goto(stack.url)
    wait_for(page, "window.dnc && window.dnc.connected && window.dnc.telemetry")
    return page


def test_frames_arrive_and_change_and_telemetry_updates(stack: Stack, browser: Any) -> None:
    page = open_page(browser, stack)
    wait_for(page, "dnc.frames >= 5 && dnc.telemetry && dnc.telemetry.cycles > 30 && dnc.telemetry.car")
    first_frames, first_digest = page.evaluate("dnc.frames"), camera_digest(page)
    first = page.evaluate("[dnc.telemetryCount, dnc.telemetry.cycles, dnc.telemetry.car.x, dnc.telemetry.car.y]")
    time.sleep(2.0)
    later = page.evaluate("[dnc.telemetryCount, dnc.telemetry.cycles, dnc.telemetry.car.x, dnc.telemetry.car.y]")
    assert page.evaluate("dnc.frames") >= first_frames + 10, "fewer than 5 frames/s reached the page"
    assert camera_digest(page) != first_digest, "the camera view did not change"
    assert later[0] >= first[0] + 10, f"telemetry did not update at >= 5 Hz: {first[0]} -> {later[0]}"
    assert later[1] > first[1], "the DMA's cycle count did not move"
    assert (later[2], later[3]) != (first[2], first[3]), "the car did not move on the map"
    t = page.evaluate("dnc.telemetry")
    assert t["mode"] == "autonomous" and t["strategy"] == "cv" and t["theta_cv"] is not None
    assert t["t_r_p50_ms"] is not None and set(t["restarts"]) >= {"web", "link", "dma", "gpio"}
    assert t["lanes"] is not None, "the overlay's lane detection did not run"
    time.sleep(6.0)  # a longer trace on the map for the picture
    shot = stack.tmp / "web.png"
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 50_000, "the screenshot is nearly empty"
    if os.environ.get("DEEPNNCAR_UPDATE_DOCS"):
        shutil.copy(shot, REPO / "docs" / "web.png")
    page.context.close()


def test_emergency_stop_puts_the_throttle_at_neutral_and_it_stays(stack: Stack, browser: Any) -> None:
    page = open_page(browser, stack)
    wait_for(page, "dnc.telemetry && !dnc.telemetry.estop")
    wait_until_driving(stack)
    t_press = page.evaluate("(() => { const t = Date.now(); document.getElementById('estop').click(); return t; })()")
    t_press /= 1000.0
    wait_for(page, "dnc.telemetry.estop === true")  # the link took it
    applied = wait_for_stops(lambda: [f for _, f in stack.since(t_press)], 3, GUARD_S, "e-stop")
    stop = stop_that_held(applied, NEUTRAL)
    t_stop = next(t for t, f in stack.since(t_press) if f is stop)
    print(f"e-stop click -> stop applied: {1000 * (t_stop - t_press):.0f} ms")  # shown with pytest -s; not judged
    page.context.close()


def test_a_second_browser_watches_but_cannot_drive(stack: Stack, browser: Any) -> None:
    driver, watcher = open_page(browser, stack), open_page(browser, stack)
    driver.click("button[data-request='livestream']")
    wait_for(driver, "dnc.telemetry.driver === 'you' && dnc.telemetry.mode === 'livestream'")
    wait_for(watcher, "dnc.telemetry.driver === 'another browser'")
    watcher.click("button[data-request='autonomous']")
    time.sleep(0.5)
    assert watcher.evaluate("dnc.telemetry.mode") == "livestream", "a watcher switched the mode"
    driver.click("#release")
    wait_for(watcher, "dnc.telemetry.driver === 'nobody'")
    watcher.click("button[data-request='data-collection']")
    wait_for(watcher, "dnc.telemetry.driver === 'you' && dnc.telemetry.mode === 'data-collection'")
    driver.context.close()
    watcher.context.close()


def test_a_keyboard_lap_in_data_collection_records_a_dataset(stack: Stack, browser: Any) -> None:
    page = open_page(browser, stack)
    page.click("button[data-request='data-collection']")
    wait_for(page, "dnc.telemetry.driver === 'you' && dnc.telemetry.mode === 'data-collection'")
    page.keyboard.press("[")
    page.keyboard.press("[")  # throttle cap 0.5 -> 0.3 m/s
    page.keyboard.press("x")  # recording on
    wait_for(page, "dnc.telemetry.recording === true")
    laps0 = page.evaluate("dnc.telemetry.laps")
    page.keyboard.down("ArrowUp")
    held = None
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and page.evaluate("dnc.telemetry.laps") <= laps0:
        lanes = page.evaluate("dnc.telemetry.lanes")  # a person watching the overlay: steer away from the lane
        want = None if not lanes or lanes[0] == lanes[1] else ("ArrowRight" if lanes[0] else "ArrowLeft")
        if want != held:
            if held:
                page.keyboard.up(held)
            if want:
                page.keyboard.down(want)
            held = want
        time.sleep(0.05)
    page.keyboard.up("ArrowUp")
    if held:
        page.keyboard.up(held)
    assert page.evaluate("dnc.telemetry.laps") > laps0, "no lap within 120 s"
    page.keyboard.press("x")  # recording off
    wait_for(page, "dnc.telemetry.recording === false")
    time.sleep(1.0)  # the writer thread's last records
    records = read_dataset(stack.dataset)
    assert len(records) > 50, f"only {len(records)} records for a lap"
    steering = {round(r.steering_duty, 1) for r in records}
    assert len(steering) >= 2 and any(r.throttle_duty > NEUTRAL for r in records)
    page.context.close()


def test_a_silent_page_leaves_the_throttle_neutral(stack: Stack, browser: Any) -> None:
    page = open_page(browser, stack)
    page.click("button[data-request='data-collection']")
    wait_for(page, "dnc.telemetry.driver === 'you'")
    page.keyboard.down("ArrowUp")
    wait_until_driving(stack)
    t_silent = page.evaluate("(() => { send = () => {}; return Date.now(); })()") / 1000.0  # socket stays open
    applied = wait_for_stops(lambda: [f for _, f in stack.since(t_silent)], 3, GUARD_S, "silent page")
    stop = stop_that_held(applied, NEUTRAL)  # the link's lost-client rule, not only GPIO's watchdog
    t_stop = next(t for t, f in stack.since(t_silent) if f is stop)
    print(f"page silent -> stop applied: {1000 * (t_stop - t_silent):.0f} ms")  # shown with pytest -s; not judged
    page.context.close()


def test_a_desk_client_and_a_browser_share_one_lease(stack: Stack, browser: Any) -> None:
    """The link actor's lease covers both sources: while the desk client drives, a browser only watches."""
    pytest.importorskip("pygame", reason="the desk client needs pygame (dev extra)")
    script = stack.tmp / "desk.jsonl"
    script.write_text(json.dumps({"t": 1.0, "button": 3}) + "\n" + json.dumps({"t": 12.0, "quit": True}) + "\n")
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    desk = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "deepnncar.cli",
            "client",
            "--car",
            stack.desk,
            "--keys",
            str(stack.keys),
            "--script",
            str(script),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    page = open_page(browser, stack)
    try:
        wait_for(page, "dnc.telemetry.driver === 'desk' && dnc.telemetry.mode === 'livestream'")
        page.click("button[data-request='autonomous']")
        time.sleep(1.0)
        assert page.evaluate("[dnc.telemetry.mode, dnc.telemetry.driver]") == ["livestream", "desk"]
        _out, err = desk.communicate(timeout=GUARD_S)
        assert desk.returncode == 0, err.decode()[-2000:]
        # The desk went quiet; after lease_timeout_s the page's heartbeats take the lease. Its click above was
        # refused, not queued, so the mode is still the desk's until the page asks again.
        wait_for(page, "dnc.telemetry.driver === 'you'", 10.0)
        assert page.evaluate("dnc.telemetry.mode") == "livestream"
        page.click("button[data-request='autonomous']")
        wait_for(page, "dnc.telemetry.mode === 'autonomous'", 10.0)
    finally:
        if desk.poll() is None:
            desk.kill()
        page.context.close()
