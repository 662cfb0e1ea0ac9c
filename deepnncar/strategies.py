"""Strategy names -> the blending rule the DMA runs (the rules live in deepnncar.simplex and deepnncar.rl)."""

from __future__ import annotations

from deepnncar.config import Config
from deepnncar.decision import Strategy


def make_strategy(cfg: Config) -> Strategy:
    """The configured strategy, starting at the supervisor's set speed."""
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
    return DynamicWeightedStrategy(speed_pwm, cfg.rl.agent.w_lec_initial, speed_cap_pwm=speed_pwm)
