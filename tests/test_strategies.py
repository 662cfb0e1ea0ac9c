"""The steering strategies: each rule, the missing-reply rules, FW threshold and speed stepping, simplex switching."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from deepnncar.decision import Command, ControllerOutputs, CvOutput, RlOutput
from deepnncar.rl.strategy import DynamicWeightedStrategy
from deepnncar.simplex import (
    CvOnlyStrategy,
    FixedWeightedParams,
    FixedWeightedStrategy,
    LecOnlyStrategy,
    SimplexParams,
    SimplexStrategy,
)

SPEED = 15.60


def cv(theta: float = 15.0, lanes: int = 2, stop: bool = False) -> CvOutput:
    return CvOutput(theta_cv=theta, lane_count=lanes, segment="straight", stop=stop)


def out(cv_out: CvOutput | None, theta_lec: float | None = None, rl: RlOutput | None = None) -> ControllerOutputs:
    return ControllerOutputs(label=1, speed_mps=0.3, cv=cv_out, theta_lec=theta_lec, rl=rl)


def all_strategies() -> list:
    return [
        CvOnlyStrategy(SPEED),
        LecOnlyStrategy(SPEED),
        SimplexStrategy(SimplexParams(), SPEED),
        FixedWeightedStrategy(FixedWeightedParams(), SPEED),
        DynamicWeightedStrategy(SPEED),
    ]


def assert_stop(cmd: Command) -> None:
    assert cmd.stop is True
    assert cmd.source == "stop"
    assert cmd.steering_duty == 15.0
    assert cmd.throttle_duty == 15.0


@pytest.mark.parametrize("strategy", all_strategies(), ids=lambda s: s.name)
def test_missing_cv_reply_stops(strategy) -> None:
    assert_stop(strategy.decide(out(None, theta_lec=17.0, rl=RlOutput(0.9, 0.1, 15.61))))


@pytest.mark.parametrize("strategy", [s for s in all_strategies() if s.name != "lec"], ids=lambda s: s.name)
def test_cv_stop_stops(strategy) -> None:
    assert_stop(strategy.decide(out(cv(15.0, lanes=0, stop=True), theta_lec=17.0, rl=RlOutput(0.9, 0.1, 15.61))))


def test_lec_only_ignores_the_lane_detectors_stop_but_not_a_missing_safe_controller() -> None:
    lec = LecOnlyStrategy(15.6)
    cmd = lec.decide(out(cv(15.0, lanes=0, stop=True), theta_lec=17.0))
    assert (cmd.steering_duty, cmd.stop, cmd.source) == (17.0, False, "lec")
    assert_stop(lec.decide(out(cv(15.0, lanes=0, stop=True), theta_lec=None)))
    assert_stop(lec.decide(out(None, theta_lec=17.0)))


@pytest.mark.parametrize("strategy", all_strategies(), ids=lambda s: s.name)
def test_missing_lec_reply_uses_safe_controller_alone(strategy) -> None:
    cmd = strategy.decide(out(cv(20.0), theta_lec=None, rl=RlOutput(0.9, 0.1, 15.61)))
    assert cmd.steering_duty == 20.0
    assert (cmd.w_lec, cmd.w_cv, cmd.source, cmd.stop) == (0.0, 1.0, "cv", False)


@pytest.mark.parametrize("strategy", all_strategies()[1:], ids=lambda s: s.name)
def test_non_finite_lec_reply_counts_as_missing(strategy) -> None:
    cmd = strategy.decide(out(cv(10.0), theta_lec=float("nan"), rl=RlOutput(0.9, 0.1, 15.61)))
    assert (cmd.steering_duty, cmd.source) == (10.0, "cv")


def test_controllers_are_honest() -> None:
    names = {s.name: s.controllers for s in all_strategies()}
    assert names == {
        "cv": frozenset(),
        "lec": frozenset({"lec"}),
        "simplex": frozenset({"lec"}),
        "fixed_weighted": frozenset({"lec"}),
        "dynamic_weighted": frozenset({"lec", "rl"}),
    }


def test_cv_only_steers_with_theta_cv_at_constant_speed() -> None:
    s = CvOnlyStrategy(15.61)
    cmd = s.decide(out(cv(10.0), theta_lec=19.0))
    assert (cmd.steering_duty, cmd.throttle_duty, cmd.source) == (10.0, 15.61, "cv")


def test_lec_only_ignores_theta_cv_and_clips() -> None:
    s = LecOnlyStrategy(15.61)
    cmd = s.decide(out(cv(10.0, lanes=1), theta_lec=18.4))
    assert (cmd.steering_duty, cmd.throttle_duty, cmd.w_lec, cmd.source) == (18.4, 15.61, 1.0, "lec")
    assert s.decide(out(cv(15.0), theta_lec=23.0)).steering_duty == 20.0


# ----- classical simplex ------------------------------------------------------------------------------------------


def test_simplex_lec_drives_while_agreeing() -> None:
    s = SimplexStrategy(SimplexParams(disagreement_threshold=2.5), SPEED)
    cmd = s.decide(out(cv(15.0), theta_lec=17.5))  # |Δ| = 2.5, not above
    assert (cmd.source, cmd.w_lec, cmd.w_cv, cmd.steering_duty) == ("lec", 1.0, 0.0, 17.5)


def test_simplex_switches_on_disagreement_and_switches_back_after_n_safe_cycles() -> None:
    s = SimplexStrategy(SimplexParams(disagreement_threshold=2.5, switch_back_cycles=3), SPEED)
    cmd = s.decide(out(cv(20.0), theta_lec=16.0))  # |Δ| = 4 -> switch now
    assert (cmd.source, cmd.w_lec, cmd.w_cv, cmd.steering_duty) == ("cv", 0.0, 1.0, 20.0)
    sources = [s.decide(out(cv(15.0), theta_lec=15.5)).source for _ in range(4)]
    assert sources == ["cv", "cv", "lec", "lec"]  # back on the 3rd consecutive safe cycle


def test_simplex_unsafe_cycle_resets_the_safe_streak() -> None:
    s = SimplexStrategy(SimplexParams(switch_back_cycles=2), SPEED)
    s.decide(out(cv(20.0), theta_lec=10.0))
    assert s.decide(out(cv(15.0), theta_lec=15.0)).source == "cv"  # streak 1
    assert s.decide(out(cv(15.0, lanes=1), theta_lec=15.0)).source == "cv"  # single lane: unsafe, streak 0
    assert s.decide(out(cv(15.0), theta_lec=15.0)).source == "cv"  # streak 1
    assert s.decide(out(cv(15.0), theta_lec=15.0)).source == "lec"  # streak 2 -> back


def test_simplex_single_lane_rule_is_configurable() -> None:
    on = SimplexStrategy(SimplexParams(switch_on_single_lane=True), SPEED)
    off = SimplexStrategy(SimplexParams(switch_on_single_lane=False), SPEED)
    assert on.decide(out(cv(15.0, lanes=1), theta_lec=15.0)).source == "cv"
    assert off.decide(out(cv(15.0, lanes=1), theta_lec=15.0)).source == "lec"


def test_simplex_latched_never_switches_back() -> None:
    s = SimplexStrategy(SimplexParams(switch_back_cycles=None), SPEED)
    s.decide(out(cv(10.0), theta_lec=20.0))
    assert {s.decide(out(cv(15.0), theta_lec=15.0)).source for _ in range(50)} == {"cv"}


def test_simplex_missing_lec_hands_control_to_cv() -> None:
    s = SimplexStrategy(SimplexParams(switch_back_cycles=1), SPEED)
    assert s.decide(out(cv(15.0), theta_lec=None)).source == "cv"
    assert s.decide(out(cv(15.0), theta_lec=15.0)).source == "lec"  # one safe cycle suffices with N = 1


# ----- fixed-weighted --------------------------------------------------------------------------------------------


def test_fw_below_threshold_lec_drives_and_speed_rises_to_cap() -> None:
    s = FixedWeightedStrategy(FixedWeightedParams(tau_sw=2.5, cap_at_initial=False), 15.600)
    speeds = [s.decide(out(cv(15.0), theta_lec=16.0)).throttle_duty for _ in range(25)]
    assert speeds[:3] == [15.601, 15.602, 15.603]
    assert speeds[-1] == 15.62  # clipped at speed_max
    cmd = s.decide(out(cv(15.0), theta_lec=16.0))
    assert (cmd.source, cmd.steering_duty) == ("lec", 16.0)


def test_fw_above_threshold_blends_0_8_0_2_and_slows() -> None:
    s = FixedWeightedStrategy(FixedWeightedParams(tau_sw=2.5), 15.600)
    cmd = s.decide(out(cv(20.0), theta_lec=16.0))  # |Δ| = 4 > 2.5
    assert cmd.source == "blend"
    assert cmd.steering_duty == pytest.approx(0.8 * 16.0 + 0.2 * 20.0)
    assert (cmd.w_lec, cmd.w_cv) == pytest.approx((0.8, 0.2))
    assert cmd.throttle_duty == pytest.approx(15.599)


def test_fw_threshold_is_strict_and_configurable() -> None:
    at = FixedWeightedStrategy(FixedWeightedParams(tau_sw=2.0), SPEED).decide(out(cv(15.0), theta_lec=17.0))
    tight = FixedWeightedStrategy(FixedWeightedParams(tau_sw=1.0), SPEED).decide(out(cv(15.0), theta_lec=17.0))
    assert at.source == "lec"
    assert tight.source == "blend"


def test_fw_speed_floor_and_initial_cap() -> None:
    s = FixedWeightedStrategy(FixedWeightedParams(), 15.605)
    for _ in range(20):
        low = s.decide(out(cv(10.0), theta_lec=20.0)).throttle_duty
    assert low == pytest.approx(15.595)  # the floor: 0.25 m/s, never standstill
    for _ in range(20):
        high = s.decide(out(cv(15.0), theta_lec=15.0)).throttle_duty
    assert high == pytest.approx(15.605)  # cap_at_initial (default): never above the run's set speed


def test_fw_missing_lec_holds_speed() -> None:
    s = FixedWeightedStrategy(FixedWeightedParams(), SPEED)
    assert s.decide(out(cv(15.0), theta_lec=None)).throttle_duty == SPEED


def test_fw_params_forbid_unknown_keys() -> None:
    with pytest.raises(ValidationError):
        FixedWeightedParams(tau=1.0)  # type: ignore[call-arg]


# ----- dynamic-weighted --------------------------------------------------------------------------------------------


def test_dw_blends_with_rl_weights_and_speed() -> None:
    s = DynamicWeightedStrategy(15.60)
    cmd = s.decide(out(cv(20.0), theta_lec=16.0, rl=RlOutput(0.75, 0.25, 15.612)))
    assert cmd.steering_duty == pytest.approx(0.75 * 16.0 + 0.25 * 20.0)
    assert (cmd.w_lec, cmd.w_cv, cmd.throttle_duty, cmd.source) == (0.75, 0.25, 15.612, "blend")


def test_dw_missing_rl_holds_last_weights_and_speed() -> None:
    s = DynamicWeightedStrategy(15.60)
    first = s.decide(out(cv(15.0), theta_lec=16.0, rl=None))
    assert (first.w_lec, first.throttle_duty) == (0.5, 15.60)  # initial weights before any RL reply
    s.decide(out(cv(15.0), theta_lec=16.0, rl=RlOutput(0.9, 0.1, 15.605)))
    held = s.decide(out(cv(20.0), theta_lec=10.0, rl=None))
    assert (held.w_lec, held.throttle_duty) == (0.9, 15.605)
    assert held.steering_duty == pytest.approx(0.9 * 10.0 + 0.1 * 20.0)
    assert s.rl_missed == 2


def test_dw_full_weights_name_the_single_controller() -> None:
    s = DynamicWeightedStrategy(15.60)
    assert s.decide(out(cv(20.0), theta_lec=16.0, rl=RlOutput(1.0, 0.0, 15.6))).source == "lec"
    assert s.decide(out(cv(20.0), theta_lec=16.0, rl=RlOutput(0.0, 1.0, 15.6))).source == "cv"


def test_dw_applies_the_agents_nu_unchanged() -> None:
    """No cap in the strategy: the supervisor's set speed is the agent's ceiling (test_rl_agent), so the throttle
    the car drives is the ν the agent is credited for."""
    s = DynamicWeightedStrategy(15.60)
    for nu in (15.62, 15.59, 15.581):
        assert s.decide(out(cv(15.0), theta_lec=15.0, rl=RlOutput(0.9, 0.1, nu))).throttle_duty == nu


def test_make_strategy_dw_starts_at_the_agents_start_below_the_ceiling() -> None:
    from deepnncar.config import Config
    from deepnncar.strategies import make_strategy

    base = Config()
    for speed, start in ((0.65, 15.60), (0.25, base.actuation.speed_to_duty(0.25))):
        cfg = base.model_copy(update={"run": base.run.model_copy(update={"strategy": "dw", "speed_mps": speed})})
        strategy = make_strategy(cfg)
        assert strategy.speed_pwm == pytest.approx(start)
