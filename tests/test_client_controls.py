"""Desk client, pure parts: the Xbox/keyboard mapping, the car-side link logic (modes, e-stop, lost link), the
DMA's action table, and the calibration merge/write."""

from __future__ import annotations

from pathlib import Path

import pytest

from deepnncar.actuation import ActuationParams
from deepnncar.calibration import Calibration as CarCalibration
from deepnncar.calibration import apply, run_calibration, scaled_curve, write_config
from deepnncar.client.controls import (
    Calibration,
    ClientParams,
    DriverState,
    command_message,
    drive_duties,
    on_axis,
    on_button,
    on_hat,
    on_key,
)
from deepnncar.config import load_config
from deepnncar.errors import UserError
from deepnncar.link import LinkLogic, LinkParams, dma_action, link_addresses
from deepnncar.messages import ClientCommand
from deepnncar.messaging.codec import decode, encode

P = ClientParams()
CAR = Calibration(from_car=True, throttle_curve=[(15.58, 0.0), (15.62, 0.65), (15.70, 1.0)])


def test_stick_and_triggers_map_to_the_cars_duty_ranges() -> None:
    s = DriverState(throttle_cap_mps=1.0)
    on_axis(s, P, P.axis_steer, -1.0)
    on_axis(s, P, P.axis_throttle, 1.0)  # fully pressed
    steer, throttle = drive_duties(s, CAR)
    assert steer == pytest.approx(10.0) and throttle == pytest.approx(15.70)
    on_axis(s, P, P.axis_steer, 0.03)  # inside the dead zone
    on_axis(s, P, P.axis_brake, 1.0)
    steer, throttle = drive_duties(s, CAR)
    assert steer == pytest.approx(15.0) and throttle == pytest.approx(15.0)  # brake: neutral (no reverse)


def test_throttle_is_neutral_until_the_car_sent_its_calibration() -> None:
    s = DriverState()
    on_axis(s, P, P.axis_throttle, 1.0)
    assert drive_duties(s, Calibration())[1] == 15.0
    assert drive_duties(s, CAR)[1] > 15.58


def test_buttons_make_requests_and_adjust_caps() -> None:
    s = DriverState(throttle_cap_mps=0.5, set_speed_mps=0.3)
    for button, request in (
        (P.button_a, "autonomous"),
        (P.button_x, "record_toggle"),
        (P.button_y, "livestream"),
        (P.button_b, "estop"),
        (P.button_start, "resume"),
    ):
        before = s.request_id
        on_button(s, P, button)
        assert (s.request, s.request_id) == (request, before + 1)
    on_button(s, P, P.button_rb)
    on_hat(s, P, 1)
    on_hat(s, P, 1)
    assert s.throttle_cap_mps == pytest.approx(0.6) and s.set_speed_mps == pytest.approx(0.4)
    f = command_message(s, CAR, session=7, seq=3, t=1.0)
    assert decode(encode(f), "client_command").request == "resume"


def test_keyboard_fallback() -> None:
    s = DriverState(throttle_cap_mps=1.0)
    on_key(s, P, "up", True)
    on_key(s, P, "right", True)
    assert drive_duties(s, CAR) == (pytest.approx(20.0), pytest.approx(15.70))
    on_key(s, P, "right", False)
    on_key(s, P, "space", True)
    assert s.steer == 0.0 and s.request == "estop"
    on_key(s, P, "escape", True)
    assert s.quit


def _cmd(seq: int, request: str = "", request_id: int = 0, throttle: float = 15.65, session: int = 1) -> ClientCommand:
    return ClientCommand(
        session=session,
        seq=seq,
        t_sent=0.0,
        steering_duty=12.0,
        throttle_duty=throttle,
        set_speed_mps=0.3,
        request=request,  # type: ignore[arg-type]
        request_id=request_id,
    )


def logic(mode: str = "data-collection") -> LinkLogic:
    return LinkLogic(LinkParams(), ActuationParams(), mode, 0.3)


def test_manual_mode_forwards_only_while_the_client_is_alive() -> None:
    lg = logic()
    assert lg.control(0.0).throttle_duty == 15.0  # no client yet
    lg.on_command(_cmd(1), 1.0)
    f = lg.control(1.01)
    assert f.client_alive and f.throttle_duty == 15.65 and f.steering_duty == 12.0
    assert dma_action(f, 0.0, 0.15, "data-collection") == "forward"
    lg.tick(1.0 + LinkParams().client_timeout_s + 0.01)
    f = lg.control(1.2)
    assert f.reason == "link lost" and not f.client_alive and f.throttle_duty == 15.0
    assert dma_action(f, 0.0, 0.15, "data-collection") == "stop"
    lg.on_command(_cmd(2), 1.3)  # RC failsafe: the driver's next command drives again
    f = lg.control(1.31)
    assert f.reason == "" and dma_action(f, 0.0, 0.15, "data-collection") == "forward"


def test_lost_link_latches_an_estop_in_autonomous_mode_too() -> None:
    lg = logic("autonomous")
    assert dma_action(lg.control(0.0), 0.0, 0.15, "autonomous") == "autonomous"  # no client: as before
    lg.on_command(_cmd(1), 1.0)
    lg.tick(2.0)
    assert dma_action(lg.control(2.0), 0.0, 0.15, "autonomous") == "stop"
    lg.on_command(_cmd(2), 3.0)  # back, but the stop holds until the driver asks
    assert lg.state.estop
    lg.on_command(_cmd(3, "autonomous", 1), 3.03)
    assert not lg.state.estop and dma_action(lg.control(3.04), 0.0, 0.15, "autonomous") == "autonomous"


def test_requests_apply_once_per_session_and_id() -> None:
    lg = logic("livestream")
    lg.on_command(_cmd(1, "record_toggle", 1), 1.0)
    assert lg.state.mode == "data-collection" and lg.state.recording
    lg.on_command(_cmd(2, "record_toggle", 1), 1.03)  # the same request repeated: no second toggle
    assert lg.state.recording
    lg.on_command(_cmd(3, "record_toggle", 1, session=2), 1.06)  # another session, while session 1 drives
    assert lg.state.recording, "a second client's request applied while the first held the lease"
    lg.on_command(_cmd(3, "record_toggle", 1), 1.09)  # session 1 drives on after the press (tests/test_lease.py)
    lg.on_command(_cmd(3, "record_toggle", 1, session=2), 2.1)  # session 1 silent > lease_timeout_s: 2 drives
    assert lg.state.recording, "a request refused while watching applied when the lease freed"
    lg.on_command(_cmd(4, "record_toggle", 2, session=2), 2.11)  # pressed again, as the driver
    assert not lg.state.recording
    lg.on_command(_cmd(4, "estop", 3, session=2), 2.13)
    assert lg.state.estop and lg.control(2.14).throttle_duty == 15.0
    lg.on_command(_cmd(5, "resume", 4, session=2), 2.16)
    assert not lg.state.estop and lg.state.mode == "data-collection"


def test_dma_action_without_link_and_when_stale() -> None:
    assert dma_action(None, 0.0, 0.15, "autonomous") == "autonomous"
    assert dma_action(None, 0.0, 0.15, "livestream") == "idle"
    live = logic()
    live.on_command(_cmd(1), 1.0)
    assert dma_action(live.control(1.0), 0.5, 0.15, "data-collection") == "idle"  # link actor silent


def test_link_addresses() -> None:
    assert link_addresses("tcp://127.0.0.1:5570") == (
        "tcp://127.0.0.1:5570",
        "tcp://127.0.0.1:5571",
        "tcp://127.0.0.1:5572",
    )
    with pytest.raises(UserError):
        link_addresses("ipc:///tmp/x")


def test_calibration_is_merged_written_atomically_and_validated(tmp_path: Path) -> None:
    cfg = load_config()
    cal = CarCalibration(15.2, 10.5, 19.6, 15.0, 0.5, 15.59, 15.72)
    out = tmp_path / "car.yaml"
    written = write_config(out, apply({"run": {"seed": 4}}, cfg, cal))
    assert written.hal == "car" and written.run.seed == 4
    assert written.actuation.steering_duty_range == (10.5, 19.6) and written.actuation.neutral_steering_duty == 15.2
    assert written.actuation.throttle_curve[0] == (15.59, 0.0) and written.actuation.throttle_curve[-1][0] == 15.72
    assert load_config(out) == written and [p.name for p in tmp_path.iterdir()] == ["car.yaml"]
    with pytest.raises(UserError, match="left"):
        apply({}, cfg, CarCalibration(15.0, 16.0, 19.6, 15.0, 0.5, 15.59, 15.72))
    assert scaled_curve([(15.58, 0.0), (15.62, 0.65), (15.70, 1.0)], 15.58, 15.70)[1] == [15.62, 0.65]


class FakePwm:
    def __init__(self) -> None:
        self.applied: list[tuple[float, float]] = []

    def set_duty(self, steering_duty: float, throttle_duty: float) -> None:
        self.applied.append((steering_duty, throttle_duty))

    def neutral(self) -> None:
        self.applied.append((15.0, 15.0))

    def close(self) -> None:
        self.neutral()


def test_interactive_prompt_drives_the_pwm_and_writes(tmp_path: Path) -> None:
    answers = iter(["15.3", "", "abc", "10.2", "", "30", "19.8", "", "1.5", "", "15.6", "", "15.71", ""])
    pwm = FakePwm()
    slept: list[float] = []
    cfg = run_calibration(None, tmp_path / "car.yaml", pwm, lambda _p: next(answers), lambda _m: None, slept.append)
    assert (15.3, 15.0) in pwm.applied and (15.3, 15.71) in pwm.applied and pwm.applied[-1] == (15.0, 15.0)
    assert (30.0, 15.0) not in pwm.applied  # refused: outside what a servo takes
    assert slept == [1.5] and cfg.car.esc_arm_s == 1.5
    assert cfg.actuation.neutral_steering_duty == 15.3 and cfg.actuation.steering_duty_range == (10.2, 19.8)
    quit_answers = iter(["q"])
    with pytest.raises(UserError, match="nothing written"):
        run_calibration(None, tmp_path / "other.yaml", FakePwm(), lambda _p: next(quit_answers), lambda _m: None)
    assert not (tmp_path / "other.yaml").exists()
