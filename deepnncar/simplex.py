"""Steering strategies run by the decision manager: CV-only, LEC-only, classical Simplex, fixed-weighted simplex.

Every strategy turns one cycle's ControllerOutputs into a Command and follows the same missing-reply rules
(docs/strategies.md, in the spirit of simplex):
- no safe-controller reply (outputs.cv is None) -> stop;
- the safe controller sees no lane (cv.stop, out of track) -> stop;
- no LEC reply (outputs.theta_lec is None) -> the safe controller steers alone.
STOP is steering centred and throttle neutral (the `actuation` config; 15 % each by default). The dynamic-weighted
strategy is in deepnncar.rl.strategy.
See docs/strategies.md for every rule, default and the choices the paper leaves open.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.actuation import ActuationParams
from deepnncar.decision import Command, ControllerOutputs, CvOutput

FULL_LANES = 2  # the lane detector sees both lane lines


class Commands:
    """Commands inside the car's limits (the `actuation` config): steering clipped to the servo's duty band (the
    LEC's regression can overshoot it), STOP at steering centre and throttle neutral."""

    def __init__(self, limits: ActuationParams | None = None) -> None:
        self.limits = limits or ActuationParams()

    def clip(self, duty: float) -> float:
        lo, hi = self.limits.steering_duty_range
        return min(hi, max(lo, duty))

    def stop(self) -> Command:
        """Neutral steering and throttle. The weights name the safe controller, whose STOP (or absence) caused it."""
        a = self.limits
        return Command(a.neutral_steering_duty, a.neutral_throttle_duty, w_lec=0.0, w_cv=1.0, stop=True, source="stop")

    def cv(self, cv: CvOutput, throttle_duty: float) -> Command:
        """The safe controller steering alone."""
        return Command(self.clip(cv.theta_cv), throttle_duty, w_lec=0.0, w_cv=1.0, stop=False, source="cv")

    def lec(self, theta_lec: float, throttle_duty: float) -> Command:
        return Command(self.clip(theta_lec), throttle_duty, w_lec=1.0, w_cv=0.0, stop=False, source="lec")

    def blend(self, theta_lec: float, theta_cv: float, w_lec: float, throttle_duty: float) -> Command:
        """theta = W_L·theta_L + W_C·theta_C with W_C = 1 − W_L (paper eq. for theta_D / theta_F)."""
        w_cv = 1.0 - w_lec
        if w_lec >= 1.0:
            return self.lec(theta_lec, throttle_duty)
        if w_cv >= 1.0:
            return Command(self.clip(theta_cv), throttle_duty, w_lec=0.0, w_cv=1.0, stop=False, source="cv")
        steering = self.clip(w_lec * theta_lec + w_cv * theta_cv)
        return Command(steering, throttle_duty, w_lec=w_lec, w_cv=w_cv, stop=False, source="blend")


def lec_reply(outputs: ControllerOutputs) -> float | None:
    """θ_L, or None when the LEC missed its deadline or answered a non-finite value (treated as no reply)."""
    theta = outputs.theta_lec
    return theta if theta is not None and math.isfinite(theta) else None


class CvOnlyStrategy:
    """The OpenCV lane detector drives alone at a constant throttle (paper's "CV" runs)."""

    name = "cv"
    controllers: frozenset[str] = frozenset()

    def __init__(self, speed_pwm: float, limits: ActuationParams | None = None) -> None:
        self.speed_pwm = speed_pwm
        self.commands = Commands(limits)

    def decide(self, outputs: ControllerOutputs) -> Command:
        if outputs.cv is None or outputs.cv.stop:
            return self.commands.stop()
        return self.commands.cv(outputs.cv, self.speed_pwm)


class LecOnlyStrategy:
    """The LEC drives alone at a constant throttle (paper's "LEC" runs).

    The paper's LEC-only car had no safe controller in the loop: θ_C never enters the steering while the LEC
    answers, and the lane detector's STOP does not stop it (a false "no lane" is the OpenCV controller's failure,
    not the LEC's; real out-of-track events are counted by the supervisor/world). The CV actor still runs, so the
    missing-reply rules of docs/strategies.md apply: no safe controller at all -> stop; a missed LEC reply falls back to
    θ_C (source "cv", visible in the trace and countable against the LEC-only run).
    """

    name = "lec"
    controllers: frozenset[str] = frozenset({"lec"})

    def __init__(self, speed_pwm: float, limits: ActuationParams | None = None) -> None:
        self.speed_pwm = speed_pwm
        self.commands = Commands(limits)

    def decide(self, outputs: ControllerOutputs) -> Command:
        cv = outputs.cv
        if cv is None:
            return self.commands.stop()
        theta_lec = lec_reply(outputs)
        if theta_lec is None:
            return self.commands.stop() if cv.stop else self.commands.cv(cv, self.speed_pwm)
        return self.commands.lec(theta_lec, self.speed_pwm)


class SimplexParams(BaseModel):
    """The classical Simplex Architecture's decision logic (the baseline the paper argues against)."""

    model_config = ConfigDict(extra="forbid")

    disagreement_threshold: float = Field(
        2.5,
        ge=0.0,
        le=10.0,
        description="|theta_L − theta_C| (duty %) above which the DM hands control to the BC, paper section "
        "'Simplex Architecture' (not given; half the OpenCV controller's 5 % steering step)",
    )
    switch_on_single_lane: bool = Field(
        True,
        description="the DM also judges the state unsafe when the lane detector sees fewer than 2 lanes, paper "
        "section 'Simplex Architecture' (safety criterion of the DM; not given)",
    )
    switch_back_cycles: int | None = Field(
        5,
        ge=1,
        le=10_000,
        description="consecutive safe, agreeing cycles after which the LEC (AC) gets control back; None latches the "
        "switch for the rest of the run; paper section 'Simplex Architecture' (not given)",
    )


class SimplexStrategy:
    """Classical simplex: W_L=1 (LEC drives) until the decision logic switches wholly to the safe controller (W_C=1).

    Unsafe cycle: |θ_L − θ_C| > disagreement_threshold, or (if switch_on_single_lane) fewer than 2 lanes seen, or no
    LEC reply. The switch is immediate (that cycle is CV-driven). While the CV drives, each safe cycle counts; on the
    switch_back_cycles-th consecutive safe cycle the LEC drives again (that cycle included). Constant throttle.
    """

    name = "simplex"
    controllers: frozenset[str] = frozenset({"lec"})

    def __init__(self, params: SimplexParams, speed_pwm: float, limits: ActuationParams | None = None) -> None:
        self.params = params
        self.commands = Commands(limits)
        self.speed_pwm = speed_pwm
        self.lec_in_control = True
        self.safe_streak = 0

    def reset(self) -> None:
        self.lec_in_control = True
        self.safe_streak = 0

    def _unsafe(self, theta_lec: float, cv: CvOutput) -> bool:
        if abs(theta_lec - cv.theta_cv) > self.params.disagreement_threshold:
            return True
        return self.params.switch_on_single_lane and cv.lane_count < FULL_LANES

    def decide(self, outputs: ControllerOutputs) -> Command:
        cv = outputs.cv
        if cv is None or cv.stop:
            return self.commands.stop()
        theta_lec = lec_reply(outputs)
        if theta_lec is None or self._unsafe(theta_lec, cv):
            self.lec_in_control = False
            self.safe_streak = 0
            return self.commands.cv(cv, self.speed_pwm)
        if not self.lec_in_control:
            self.safe_streak += 1
            n = self.params.switch_back_cycles
            if n is None or self.safe_streak < n:
                return self.commands.cv(cv, self.speed_pwm)
            self.lec_in_control = True
            self.safe_streak = 0
        return self.commands.lec(theta_lec, self.speed_pwm)


class FixedWeightedParams(BaseModel):
    """The paper's fixed-weighted simplex strategy (arguing machines with a blended fallback)."""

    model_config = ConfigDict(extra="forbid")

    tau_sw: float = Field(
        2.5,
        ge=0.0,
        le=10.0,
        description="tau_SW, steering argument threshold (duty %), paper section 'Fixed-Weighted Simplex Strategy' "
        "(not given; default = half the OpenCV controller's 5 % step, see docs/strategies.md)",
    )
    w_lec: float = Field(
        0.8, ge=0.0, le=1.0, description="W_L of theta_F = 0.8·theta_L + 0.2·theta_C, paper eq. 'Eqn:argue'"
    )
    delta_nu: float = Field(
        0.001, gt=0.0, le=0.01, description="delta nu, throttle duty step %, paper eq. 'Eqn:speedvariation'"
    )
    speed_min: float = Field(
        15.595,
        ge=15.0,
        le=16.0,
        description="lower end of nu, %: 0.25 m/s, the slowest speed of the paper's experiments ('Evaluation'); "
        "the RL range's 15.58 % is standstill, where a decrementing FW would stall and need the supervisor",
    )
    speed_max: float = Field(
        15.62, ge=15.0, le=16.0, description="upper end of nu, %, paper section 'The Learning Approach'"
    )
    cap_at_initial: bool = Field(
        True,
        description="nu never rises above the run's initial set speed (keeps a run at the speed it was set to, "
        "as in the paper's speed-sweep experiments); paper section 'Fixed-Weighted Simplex Strategy' (not given)",
    )


class FixedWeightedStrategy:
    """θ_L drives while |θ_L − θ_C| ≤ τ_SW and ν rises by δν; on an argument θ_F = 0.8·θ_L + 0.2·θ_C and ν falls by δν.

    ν stays within [speed_min, min(speed_max, initial speed) if cap_at_initial else speed_max]. A missed LEC reply
    means no argument can be judged: the CV steers alone and ν is held.
    """

    name = "fixed_weighted"
    controllers: frozenset[str] = frozenset({"lec"})

    def __init__(self, params: FixedWeightedParams, speed_pwm: float, limits: ActuationParams | None = None) -> None:
        self.commands = Commands(limits)
        if params.speed_min > params.speed_max:
            raise ValueError(f"speed_min {params.speed_min} > speed_max {params.speed_max}")
        self.params = params
        self.initial_speed_pwm = speed_pwm
        self.speed_hi = min(params.speed_max, speed_pwm) if params.cap_at_initial else params.speed_max
        self.speed_hi = max(self.speed_hi, params.speed_min)
        self.speed_pwm = min(self.speed_hi, max(params.speed_min, speed_pwm))

    def reset(self) -> None:
        self.speed_pwm = min(self.speed_hi, max(self.params.speed_min, self.initial_speed_pwm))

    def _step_speed(self, direction: float) -> None:
        # Round to the 0.001 % grid's precision so repeated steps do not drift in floating point.
        nu = round(self.speed_pwm + direction * self.params.delta_nu, 6)
        self.speed_pwm = min(self.speed_hi, max(self.params.speed_min, nu))

    def decide(self, outputs: ControllerOutputs) -> Command:
        cv = outputs.cv
        if cv is None or cv.stop:
            return self.commands.stop()
        theta_lec = lec_reply(outputs)
        if theta_lec is None:
            return self.commands.cv(cv, self.speed_pwm)
        if abs(theta_lec - cv.theta_cv) > self.params.tau_sw:
            self._step_speed(-1.0)
            return self.commands.blend(theta_lec, cv.theta_cv, self.params.w_lec, self.speed_pwm)
        self._step_speed(+1.0)
        return self.commands.lec(theta_lec, self.speed_pwm)
