"""Task-offload policy: when to move the RL task to a fog device and when to bring it back (paper, 'Fog Device
Selection and Task Offloading').

The paper offloads once the forecast temperature exceeds 70 °C and a fog device has been selected, and brings the
task back when the forecast falls below 70 °C. We add a hysteresis band (return below trigger − hysteresis) so forecast
noise around the trigger does not hand the task back and forth every monitoring period, and a failover: an unhealthy
link to the fog device brings the task back on board at once, whatever the temperature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

OffloadState = Literal["onboard", "offloaded"]


class OffloadParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    trigger_c: float = Field(
        70.0,
        ge=30.0,
        le=85.0,
        description="offload trigger on the forecast temperature in °C (paper: 70 °C soft limit), "
        "paper section 'Fog Device Selection and Task Offloading'",
    )
    hysteresis_c: float = Field(
        1.0,
        ge=0.0,
        le=20.0,
        description="return on board when the forecast falls below trigger_c − hysteresis_c (°C); the paper returns "
        "below 70 °C, i.e. 0 — departure, see docs/resource-manager.md",
    )

    @property
    def return_below_c(self) -> float:
        return self.trigger_c - self.hysteresis_c


@dataclass(frozen=True)
class OffloadTransition:
    """One change of state, for logging: why it happened and which device is involved."""

    state: OffloadState
    device: str | None
    reason: str


class OffloadPolicy:
    """State machine onboard ⇄ offloaded, fed once per forecast.

    - onboard → offloaded: forecast ≥ trigger, a device is selected and its link is healthy.
    - offloaded → onboard: forecast < trigger − hysteresis (cooled down), or the link is unhealthy (failover).
    - After a failover the task goes back out as soon as the link is healthy again *and it is still hot*, where still
      hot means the forecast is at or above the return threshold (we left because of the link, not the temperature).
    While offloaded the task stays on the device it was sent to, even if another device is now selected: moving it
    costs a handover, and `link_healthy` says whether that device still answers.
    """

    def __init__(self, params: OffloadParams | None = None) -> None:
        self._params = params or OffloadParams()
        self._state: OffloadState = "onboard"
        self._device: str | None = None
        self._failed_over = False
        self._last: OffloadTransition | None = None

    @property
    def state(self) -> OffloadState:
        return self._state

    @property
    def device(self) -> str | None:
        """The fog device running the task while offloaded, else None."""
        return self._device

    @property
    def last_transition(self) -> OffloadTransition | None:
        return self._last

    def update(self, forecast_c: float, selected_device: str | None, link_healthy: bool) -> OffloadState:
        """Advance on one forecast (°C, `horizon` ahead); `link_healthy` is the health of the link to the device in
        use while offloaded, else to `selected_device`. A non-finite forecast changes nothing."""
        self._last = None
        if not math.isfinite(forecast_c):
            return self._state
        if self._state == "offloaded":
            self._update_offloaded(forecast_c, link_healthy)
        else:
            self._update_onboard(forecast_c, selected_device, link_healthy)
        return self._state

    def _update_offloaded(self, forecast_c: float, link_healthy: bool) -> None:
        if not link_healthy:
            self._go("onboard", None, f"failover: link to {self._device} unhealthy")
            self._failed_over = True
        elif forecast_c < self._params.return_below_c:
            self._go("onboard", None, f"forecast {forecast_c:.2f} °C < {self._params.return_below_c:.2f} °C")

    def _update_onboard(self, forecast_c: float, selected_device: str | None, link_healthy: bool) -> None:
        threshold = self._params.return_below_c if self._failed_over else self._params.trigger_c
        if forecast_c < self._params.return_below_c:
            self._failed_over = False  # cooled down on board: the failover episode is over
        if forecast_c < threshold or selected_device is None or not link_healthy:
            return
        why = "resume after failover" if self._failed_over else "forecast"
        self._go("offloaded", selected_device, f"{why}: {forecast_c:.2f} °C ≥ {threshold:.2f} °C")
        self._failed_over = False

    def _go(self, state: OffloadState, device: str | None, reason: str) -> None:
        self._last = OffloadTransition(
            state=state, device=device if state == "offloaded" else self._device, reason=reason
        )
        self._state = state
        self._device = device
