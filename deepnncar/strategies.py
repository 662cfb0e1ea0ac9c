"""Strategy names -> the blending rule the DMA runs (the rules live in deepnncar.simplex and deepnncar.rl)."""

from __future__ import annotations

from deepnncar.config import Config
from deepnncar.decision import Strategy


def strategy_classes() -> dict[str, type]:
    """Config name -> blending rule; each class says, in `controllers`, which actors it asks besides cv."""
    from deepnncar.rl.strategy import DynamicWeightedStrategy
    from deepnncar.simplex import CvOnlyStrategy, FixedWeightedStrategy, LecOnlyStrategy, SimplexStrategy

    return {
        "cv": CvOnlyStrategy,
        "lec": LecOnlyStrategy,
        "simplex": SimplexStrategy,
        "fw": FixedWeightedStrategy,
        "dw": DynamicWeightedStrategy,
    }


def needed_controllers(strategy: str) -> frozenset[str]:
    """The controller actors a strategy's cycle asks: cv always (its STOP is the out-of-track signal, even for lec),
    and the strategy's own `controllers`."""
    return frozenset({"cv"}) | strategy_classes()[strategy].controllers  # type: ignore[attr-defined]


def make_strategy(cfg: Config) -> Strategy:
    """The configured strategy; cv/lec/simplex/fw start at the supervisor's set speed (FW then varies it)."""
    speed_pwm = cfg.actuation.speed_to_duty(cfg.run.speed_mps)
    name = cfg.run.strategy
    cls = strategy_classes()[name]
    limits = cfg.actuation
    if name in ("cv", "lec"):
        return cls(speed_pwm, limits=limits)
    if name in ("simplex", "fw"):
        return cls(getattr(cfg, name), speed_pwm, limits=limits)
    # DW: the set speed is the agent's ceiling ν_MAX (load_agent); until its first reply, the agent's start ν.
    return cls(min(speed_pwm, cfg.rl.agent.speed_pwm_initial), cfg.rl.agent.w_lec_initial, limits=limits)
