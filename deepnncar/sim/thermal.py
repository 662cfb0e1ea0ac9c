"""A lumped RC model of the Raspberry Pi 3's SoC temperature: C·dT/dt = P(load) − (T − T_amb)/R.

The defaults are fitted to the Pi 3's log measured on the real DeepNNCar (scope-lab-vu/deep-nn-car), driven by its
logged CPU % (`scripts/thermal_vs_real.py`, docs/resource-manager.md): with P 1.5 W idle and 4 W at full load
(estimates; only R·P is identifiable from the log), R = 21.7 K/W, T_amb = 17.8 °C and τ = R·C = 434 s. Steady
states: 50.4 °C idle, 104.6 °C at full load (the real car ran at 30-40 % CPU, 66-73 °C). The simulated
thermometer reads in the real sensor's 0.538 °C steps.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class ThermalParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    ambient_c: float = Field(17.8, ge=-20.0, le=60.0, description="T_amb, lab air (°C), section 'Resource Manager'")
    r_k_per_w: float = Field(21.7, gt=0.0, le=100.0, description="R, SoC-to-air thermal resistance (K/W)")
    tau_s: float = Field(434.0, gt=0.0, le=10_000.0, description="tau = R·C, thermal time constant (s)")
    p_idle_w: float = Field(1.5, ge=0.0, le=20.0, description="P at 0 % CPU load (W)")
    p_full_w: float = Field(4.0, ge=0.0, le=20.0, description="P at 100 % CPU load (W)")
    time_scale: float = Field(1.0, gt=0.0, le=10_000.0, description="speed-up of thermal time (1 = real)")
    sensor_step_c: float = Field(
        0.538,
        ge=0.0,
        le=5.0,
        description="resolution of the simulated thermometer (°C; 0 = exact); the real Pi 3 reads in 0.538 °C steps",
    )

    def steady_state_c(self, cpu_load: float) -> float:
        return self.ambient_c + self.r_k_per_w * self.power_w(cpu_load)

    def power_w(self, cpu_load: float) -> float:
        load = min(max(cpu_load, 0.0), 1.0)
        return self.p_idle_w + (self.p_full_w - self.p_idle_w) * load


def quantise_reading(temperature_c: float, step_c: float) -> float:
    """What a thermometer of resolution step_c reads (0 = exact): the nearest multiple of the step."""
    if step_c <= 0.0:
        return temperature_c
    return round(temperature_c / step_c) * step_c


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
