"""The dynamic-weighted simplex strategy: θ_D = W_L·θ_L + W_C·θ_C with W_L, W_C and ν from the RL agent."""

from __future__ import annotations

from deepnncar.actuation import ActuationParams
from deepnncar.decision import Command, ControllerOutputs
from deepnncar.simplex import Commands, lec_reply


class DynamicWeightedStrategy:
    """Blend with the RL agent's latest weights and set speed (paper eq. 'Eqn:DeepNNCar').

    No RL reply this cycle: hold the last weights and speed (docs/strategies.md). No LEC reply: the CV steers alone at
    the current set speed. No CV reply or CV STOP: stop. The agent's ν is applied as it is: the supervisor's set speed
    is the agent's ceiling ν_MAX (QLearningAgent.set_speed_ceiling), never a cap here, so the throttle the car drives
    is the ν the agent is credited for (docs/strategies.md).
    """

    name = "dynamic_weighted"
    controllers: frozenset[str] = frozenset({"lec", "rl"})

    def __init__(
        self, speed_pwm_initial: float, w_lec_initial: float = 0.5, limits: ActuationParams | None = None
    ) -> None:
        self.commands = Commands(limits)
        if not 0.0 <= w_lec_initial <= 1.0:
            raise ValueError(f"w_lec_initial {w_lec_initial} outside [0, 1]")
        self.initial = (w_lec_initial, speed_pwm_initial)
        self.w_lec = w_lec_initial
        self.speed_pwm = speed_pwm_initial
        self.rl_missed = 0  # cycles that held the last weights

    def reset(self) -> None:
        self.w_lec, self.speed_pwm = self.initial

    def decide(self, outputs: ControllerOutputs) -> Command:
        rl = outputs.rl
        if rl is None:
            self.rl_missed += 1
        else:
            self.w_lec = min(1.0, max(0.0, rl.w_lec))
            self.speed_pwm = rl.speed_pwm
        cv = outputs.cv
        if cv is None or cv.stop:
            return self.commands.stop()
        theta_lec = lec_reply(outputs)
        if theta_lec is None:
            return self.commands.cv(cv, self.speed_pwm)
        return self.commands.blend(theta_lec, cv.theta_cv, self.w_lec, self.speed_pwm)
