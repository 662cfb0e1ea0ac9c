"""One driver at a time: the pure lease, the desk link's use of it (LinkLogic) and the web actor's (WebControl)."""

from __future__ import annotations

from typing import Any

import pytest

from deepnncar.actuation import ActuationParams
from deepnncar.lease import Lease
from deepnncar.link import LinkLogic, LinkParams
from deepnncar.messages import ClientCommand, WebInput
from deepnncar.web.control import WebControl

TIMEOUT = 0.12  # silent this long: neutral
LEASE = 1.0  # silent this long: another client may take over
NEUTRAL = 15.0


# --- the lease ---------------------------------------------------------------------------------------------------
def test_a_second_holder_waits_until_release() -> None:
    lease = Lease(TIMEOUT)
    assert lease.holder(0.0) is None
    assert lease.acquire("a", 0.0)
    assert not lease.acquire("b", 0.05)
    assert lease.refresh("a", 0.1) and not lease.refresh("b", 0.1)
    assert not lease.release("b", 0.15) and lease.held_by("a", 0.15)
    assert lease.release("a", 0.16)
    assert lease.holder(0.16) is None
    assert lease.acquire("b", 0.17) and lease.held_by("b", 0.17)


def test_a_silent_holder_loses_the_lease_and_refresh_never_takes_it() -> None:
    lease = Lease(TIMEOUT)
    lease.acquire("a", 1.0)
    assert lease.held_by("a", 1.0 + TIMEOUT - 0.001)
    assert lease.holder(1.0 + TIMEOUT) is None  # silence for timeout_s ends it
    assert not lease.refresh("a", 1.2), "a refresh must not take a free lease"
    assert lease.acquire("b", 1.2)
    assert not lease.acquire("a", 1.25)


def test_lease_refuses_a_zero_timeout() -> None:
    with pytest.raises(ValueError):
        Lease(0.0)


# --- the desk link (LinkLogic) -------------------------------------------------------------------------------------
def command(
    session: int, t: float, throttle: float = 15.65, request: str = "", request_id: int = 0, steering: float = 12.0
) -> ClientCommand:
    return ClientCommand(
        session=session,
        seq=1,
        t_sent=t,
        steering_duty=steering,
        throttle_duty=throttle,
        set_speed_mps=0.3,
        request=request,  # type: ignore[arg-type]
        request_id=request_id,
    )


def link(mode: str = "data-collection") -> LinkLogic:
    return LinkLogic(LinkParams(client_timeout_s=TIMEOUT, lease_timeout_s=LEASE), ActuationParams(), mode, 0.3)


def test_a_second_desk_client_cannot_drive_until_the_first_lets_go() -> None:
    logic = link()
    assert logic.on_command(command(1, 0.0), 0.0)
    assert not logic.on_command(command(2, 0.01, throttle=15.7, steering=18.0), 0.01)
    f = logic.control(0.02)
    assert f.driver == 1 and f.steering_duty == 12.0, "the second client's command was applied"
    assert not logic.on_command(command(2, 0.03, request="autonomous", request_id=1), 0.03)
    assert logic.state.mode == "data-collection", "a watcher switched the mode"
    logic.on_command(command(1, 0.05, request="release", request_id=1), 0.05)
    f = logic.control(0.06)
    assert f.driver is None and f.throttle_duty == NEUTRAL and f.reason == "driver let go"
    assert logic.on_command(command(2, 0.07, steering=18.0), 0.07)
    f = logic.control(0.08)
    assert f.driver == 2 and f.steering_duty == 18.0 and f.reason == ""


def test_a_silent_desk_driver_is_neutral_at_once_and_hands_over_after_the_lease() -> None:
    logic = link()
    logic.on_command(command(1, 0.0), 0.0)
    assert not logic.on_command(command(2, 0.1), 0.1)
    logic.tick(TIMEOUT)
    f = logic.control(TIMEOUT)
    assert f.throttle_duty == NEUTRAL and f.driver == 1  # RC failsafe first; the lease is still held
    assert not logic.on_command(command(2, 0.5), 0.5), "another client took the lease before lease_timeout_s"
    assert logic.on_command(command(1, 0.6), 0.6)  # the driver is back: it drives again
    assert logic.control(0.61).throttle_duty == 15.65
    assert logic.on_command(command(2, 0.6 + LEASE), 0.6 + LEASE)
    assert logic.control(0.61 + LEASE).driver == 2


def test_a_watchers_estop_applies_once_and_it_still_cannot_resume() -> None:
    logic = link("autonomous")
    logic.on_command(command(1, 0.0), 0.0)
    logic.on_command(command(2, 0.01, request="estop", request_id=1), 0.01)
    assert logic.state.estop and logic.control(0.02).throttle_duty == NEUTRAL
    logic.on_command(command(2, 0.03, request="resume", request_id=2), 0.03)
    assert logic.state.estop, "a watcher lifted the e-stop"
    logic.on_command(command(1, 0.04, request="resume", request_id=1), 0.04)
    assert not logic.state.estop


def test_a_watchers_request_is_refused_not_queued_for_when_the_lease_frees() -> None:
    logic = link()
    logic.on_command(command(1, 0.0), 0.0)
    logic.on_command(command(2, 0.01, request="autonomous", request_id=1), 0.01)
    logic.on_command(command(1, 0.02, request="release", request_id=1), 0.02)
    assert logic.on_command(command(2, 0.03, request="autonomous", request_id=1), 0.03)  # repeated, as clients do
    assert logic.state.mode == "data-collection", "a request refused while watching applied later"
    logic.on_command(command(2, 0.04, request="autonomous", request_id=2), 0.04)  # pressed again: applies
    assert logic.state.mode == "autonomous"


def test_a_press_while_the_old_driver_is_gone_applies_when_its_lease_lapses() -> None:
    """A desk client that quit leaves its lease for lease_timeout_s; a new client's A press in that second (the
    client restarted fast, seen on a fresh-clone CI run) must not be lost."""
    logic = link()
    logic.on_command(command(1, 0.0), 0.0)  # the old client's last command
    for t in (0.05, 0.3, 0.6, 0.9):  # the new client, A pressed at once (within client_timeout_s) and repeated
        assert not logic.on_command(command(2, t, request="autonomous", request_id=1), t)
    assert logic.state.mode == "data-collection" and logic.control(0.95).driver == 1
    assert logic.on_command(command(2, LEASE + 0.01, request="autonomous", request_id=1), LEASE + 0.01)
    assert logic.state.mode == "autonomous" and logic.control(LEASE + 0.02).driver == 2


def test_a_press_while_the_driver_is_silent_is_refused_once_it_is_back() -> None:
    logic = link()
    logic.on_command(command(1, 0.0), 0.0)
    logic.on_command(command(2, 0.3, request="autonomous", request_id=1), 0.3)  # driver silent: waits
    logic.on_command(command(1, 0.5), 0.5)  # the driver is back (a Wi-Fi hiccup): it was driving after the press
    logic.on_command(command(2, 0.51, request="autonomous", request_id=1), 0.51)
    logic.on_command(command(1, 0.6, request="release", request_id=1), 0.6)
    assert logic.on_command(command(2, 0.7, request="autonomous", request_id=1), 0.7)
    assert logic.state.mode == "data-collection", "a request refused while the driver drove applied later"


def test_a_press_the_driver_outlived_is_refused_even_when_the_lease_lapses() -> None:
    logic = link()
    logic.on_command(command(2, 0.0, request="autonomous", request_id=1), 0.0)  # nobody drives: it applies
    logic.on_command(command(2, 0.01, request="release", request_id=2), 0.01)
    logic.on_command(command(1, 0.02), 0.02)  # another client drives
    logic.on_command(command(2, 0.03, request="livestream", request_id=3), 0.03)  # pressed while it drives
    logic.on_command(command(1, 0.06), 0.06)  # its last command, after the press
    assert logic.on_command(command(2, 0.07 + LEASE, request="livestream", request_id=3), 0.07 + LEASE)
    assert logic.state.mode == "autonomous", "a press made while another client drove applied later"


def test_a_stale_release_does_not_drop_a_new_lease() -> None:
    """The client repeats its last request in every message; a release applies once per request_id."""
    logic = link()
    logic.on_command(command(1, 0.0, request="release", request_id=1), 0.0)
    assert logic.on_command(command(1, 0.01, request="release", request_id=1), 0.01)
    assert logic.control(0.02).driver == 1


def test_releasing_in_autonomous_mode_latches_the_stop() -> None:
    logic = link("autonomous")
    logic.on_command(command(1, 0.0), 0.0)
    logic.on_command(command(1, 0.01, request="release", request_id=1), 0.01)
    assert logic.state.estop and logic.state.reason == "driver let go"


# --- the web actor's browsers (WebControl) ------------------------------------------------------------------------
def web_input(seq: int, **fields: Any) -> WebInput:
    return WebInput(seq=seq, **fields)


def test_the_first_browser_to_drive_holds_the_lease_and_heartbeats_keep_it() -> None:
    web = WebControl(ActuationParams(), TIMEOUT, 0.3)
    web.connect(1)
    web.connect(2)
    assert web.on_input(1, web_input(1), 0.0) == [], "a bare heartbeat took the lease"
    out = web.on_input(1, web_input(2, key="ArrowUp", down=True), 0.01)
    assert len(out) == 1 and out[0].session == 1 and out[0].throttle_duty > NEUTRAL
    assert web.on_input(2, web_input(1, key="ArrowLeft", down=True), 0.02) == []
    assert web.on_input(1, web_input(3), 0.1)[0].throttle_duty > NEUTRAL  # the heartbeat keeps it, and drives
    assert web.on_input(2, web_input(2, request="autonomous"), 0.15) == []
    assert web.driver(0.15) == 1


def test_a_watching_browser_may_stop_the_car_once_per_press() -> None:
    web = WebControl(ActuationParams(), TIMEOUT, 0.3)
    web.connect(1)
    web.connect(2)
    web.on_input(1, web_input(1, key="ArrowUp", down=True), 0.0)
    out = web.on_input(2, web_input(1, key=" ", down=True), 0.01)
    assert [c.request for c in out] == ["estop"] and out[0].session == 2
    assert web.on_input(2, web_input(2), 0.02) == [], "the same e-stop press went out twice"
    assert web.driver(0.02) == 1


def test_a_browsers_request_refused_while_watching_is_not_sent_when_it_drives() -> None:
    web = WebControl(ActuationParams(), LEASE, 0.3)
    web.connect(1)
    web.connect(2)
    web.on_input(1, web_input(1, key="ArrowUp", down=True), 0.0)
    assert web.on_input(2, web_input(1, request="autonomous"), 0.01) == []
    web.disconnect(1, 0.02)
    out = web.on_input(2, web_input(2, key="ArrowLeft", down=True), 0.03)
    assert out[0].session == 2 and out[0].request == "", "the refused 'autonomous' went out later"
    assert web.on_input(2, web_input(3, request="autonomous"), 0.04)[0].request == "autonomous"


def test_a_closed_page_releases_at_once_and_a_silent_one_after_the_timeout() -> None:
    web = WebControl(ActuationParams(), LEASE, 0.3)
    for s in (1, 2, 3):
        web.connect(s)
    web.on_input(1, web_input(1, request="livestream"), 0.0)
    out = web.disconnect(1, 0.05)
    assert [c.request for c in out] == ["release"]
    assert web.on_input(2, web_input(1, key="ArrowRight", down=True), 0.06)[0].steering_duty > NEUTRAL
    assert web.on_input(3, web_input(1, key="ArrowUp", down=True), 0.06 + LEASE - 0.01) == []
    assert web.on_input(3, web_input(2, key="ArrowUp", down=True), 0.06 + LEASE)[0].session == 3


def test_the_pad_maps_like_the_desk_clients_xbox_pad() -> None:
    """Gamepad API standard layout -> the desk client's SDL mapping: stick steers, RT throttles, LT brakes,
    B stops, D-pad up raises the set speed."""
    web = WebControl(ActuationParams(), TIMEOUT, 0.3)
    web.connect(1)
    buttons = [0.0] * 17
    buttons[7] = 1.0  # RT
    out = web.on_input(1, web_input(1, pad_axes=[-1.0, 0.0, 0.0, 0.0], pad_buttons=buttons), 0.0)[0]
    assert out.steering_duty == 10.0 and out.throttle_duty > NEUTRAL
    buttons[6] = 1.0  # LT: brake
    buttons[12] = 1.0  # D-pad up
    out = web.on_input(1, web_input(2, pad_axes=[0.0] * 4, pad_buttons=buttons), 0.01)[0]
    assert out.throttle_duty == NEUTRAL and out.set_speed_mps == pytest.approx(0.35)
    out = web.on_input(1, web_input(3, pad_axes=[0.0] * 4, pad_buttons=buttons), 0.02)[0]
    assert out.set_speed_mps == pytest.approx(0.35), "a held D-pad counted twice"
    buttons[1] = 1.0  # B
    out = web.on_input(1, web_input(4, pad_axes=[0.0] * 4, pad_buttons=buttons), 0.03)[0]
    assert out.request == "estop"
