"""A lumped RC model of the Raspberry Pi 3's SoC temperature: C·dT/dt = P(load) − (T − T_amb)/R.

With the defaults the steady states are T_amb + R·P: 25 + 14·1.5 = 46 °C idle and 25 + 14·4 = 81 °C at full load
(ANCHORS.md gives R ≈ 10–14 K/W; R = 14 K/W with 25 °C ambient is the pair that hits both figures), and the time
constant is τ = R·C = 200 s.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class ThermalParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ambient_c: float = Field(25.0, ge=-20.0, le=60.0, description="T_amb, lab air (°C), section 'Resource Manager'")
    r_k_per_w: float = Field(14.0, gt=0.0, le=100.0, description="R, SoC-to-air thermal resistance (K/W)")
    tau_s: float = Field(200.0, gt=0.0, le=10_000.0, description="tau = R·C, thermal time constant (s)")
    p_idle_w: float = Field(1.5, ge=0.0, le=20.0, description="P at 0 % CPU load (W)")
    p_full_w: float = Field(4.0, ge=0.0, le=20.0, description="P at 100 % CPU load (W)")
    time_scale: float = Field(1.0, gt=0.0, le=10_000.0, description="speed-up of thermal time (1 = real)")

    def steady_state_c(self, cpu_load: float) -> float:
        return self.ambient_c + self.r_k_per_w * self.power_w(cpu_load)

    def power_w(self, cpu_load: float) -> float:
        load = min(max(cpu_load, 0.0), 1.0)
        return self.p_idle_w + (self.p_full_w - self.p_idle_w) * load


class Thermal:
    """Integrates the RC model exactly for piecewise-constant load."""

    def __init__(self, params: ThermalParams, t0_c: float) -> None:
        self.params = params
        self.temperature_c = t0_c

    def step(self, dt_s: float, cpu_load: float) -> float:
        """Advance dt_s seconds of world time at the given CPU load in [0, 1]; returns the new temperature (°C)."""
        p = self.params
        target = p.steady_state_c(cpu_load)
        decay = math.exp(-max(dt_s, 0.0) * p.time_scale / p.tau_s)
        self.temperature_c = target + (self.temperature_c - target) * decay
        return self.temperature_c
