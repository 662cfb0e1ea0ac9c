"""Strategy names -> the blending rule the DMA runs (the rules live in deepnncar.simplex and deepnncar.rl)."""

from __future__ import annotations

from deepnncar.config import Config
from deepnncar.decision import Strategy

# the controller actors each strategy asks every cycle
STRATEGY_CONTROLLERS: dict[str, frozenset[str]] = {
    "cv": frozenset({"cv"}),
    "lec": frozenset({"cv", "lec"}),  # the OpenCV actor still runs: its STOP is the out-of-track signal
    "simplex": frozenset({"cv", "lec"}),
    "fw": frozenset({"cv", "lec"}),
    "dw": frozenset({"cv", "lec", "rl"}),
}


def make_strategy(cfg: Config) -> Strategy:
    """The configured strategy; cv/lec/simplex/fw start at the supervisor's set speed (FW then varies it)."""
    from deepnncar.rl.strategy import DynamicWeightedStrategy
    from deepnncar.simplex import CvOnlyStrategy, FixedWeightedStrategy, LecOnlyStrategy, SimplexStrategy

    speed_pwm = cfg.actuation.speed_to_duty(cfg.run.speed_mps)
    name = cfg.run.strategy
    if name == "cv":
        return CvOnlyStrategy(speed_pwm)
    if name == "lec":
        return LecOnlyStrategy(speed_pwm)
    if name == "simplex":
        return SimplexStrategy(cfg.simplex, speed_pwm)
    if name == "fw":
        return FixedWeightedStrategy(cfg.fw, speed_pwm)
    # DW: the set speed is the agent's ceiling ν_MAX (load_agent); until its first reply, the agent's start ν.
    return DynamicWeightedStrategy(min(speed_pwm, cfg.rl.agent.speed_pwm_initial), cfg.rl.agent.w_lec_initial)
