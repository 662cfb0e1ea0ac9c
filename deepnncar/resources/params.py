"""Parameters of the resource manager (paper section 'Resource Management'); the lead composes them into the config."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from deepnncar.resources.fog import FogDevice
from deepnncar.resources.offload import OffloadParams


class ResourceManagerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    monitor_period_s: float = Field(
        30.0,
        gt=0.0,
        le=600.0,
        description="period of the CPU %/temperature sample (psutil 'once every 30 seconds'), "
        "paper section 'Resource Monitoring'",
    )
    forecast_horizon_s: float = Field(
        30.0,
        gt=0.0,
        le=600.0,
        description="how far ahead the temperature is forecast ('in the next 30 seconds'), "
        "paper section 'Temperature Forecasting'",
    )
    forecaster_model: str = Field(
        "forecaster",
        min_length=1,
        description="forecaster file stem under models/ (<stem>.npz + <stem>.json); not a paper parameter",
    )
    offload: OffloadParams = Field(default_factory=OffloadParams)
    safe_distance_m: float = Field(
        0.09,
        gt=0.0,
        le=1.0,
        description="d_S, safe distance for ν_MAX = d_S / T_R (0.09 m on the paper's track), "
        "paper section 'Fog Device Selection and Task Offloading'",
    )
    pipeline_window: int = Field(
        20,
        ge=1,
        le=10_000,
        description="number of recent T_R (pipeline_time) samples behind the ν_MAX estimate; not in the paper",
    )
    pipeline_percentile: float = Field(
        90.0,
        ge=0.0,
        le=100.0,
        description="percentile of the T_R window used for ν_MAX (robust and conservative); not in the paper",
    )
    fog_ping_period_s: float = Field(
        10.0,
        gt=0.0,
        le=600.0,
        description="latency ping every 10 s to each fog device, paper section 'Fog Device Selection and Task "
        "Offloading'",
    )
    fog_select_after_s: float = Field(
        30.0,
        gt=0.0,
        le=3600.0,
        description="select the fog device every 30 s, paper section 'Fog Device Selection and Task Offloading'",
    )
    fog_window: int = Field(
        3,
        ge=1,
        le=100,
        description="average of the latest three pings, paper section 'Fog Device Selection and Task Offloading'",
    )
    fog_ping_timeout_s: float = Field(
        1.0,
        gt=0.0,
        le=60.0,
        description="a ping without an answer within this time counts as unreachable; not in the paper",
    )
    fog_devices: list[FogDevice] = Field(
        default_factory=list,
        description="the known fog devices (the paper assumes prior knowledge, no online discovery)",
    )
