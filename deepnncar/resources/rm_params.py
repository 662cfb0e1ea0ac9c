"""Run-time parameters of the resource manager actor and of the offload links: the paper's RM parameters
(`ResourceManagerParams`) plus what running it as processes needs (keys, deadlines, periods, the Pi 3 scale)."""

from __future__ import annotations

from pydantic import Field

from deepnncar.resources.params import ResourceManagerParams


class RmRuntimeParams(ResourceManagerParams):
    enabled: bool = Field(False, description="run the resource manager actor (paper section 'Resource Management')")
    keys_dir: str = Field(
        "keys",
        min_length=1,
        description="CurveZMQ keys from `deepnncar keys`: car.key_secret (this car), fog.key or <device>.key "
        "(the fog devices' public keys); relative paths are taken from the working directory",
    )
    sample_log: str | None = Field(None, description="append the monitoring samples (JSON lines) here; None: off")
    fog_rl_deadline_s: float = Field(
        0.06,
        gt=0.0,
        le=5.0,
        description="DMA waits this long for the fog device's RL reply before asking the local RL actor in the same "
        "cycle (failover); not in the paper",
    )
    handover_deadline_s: float = Field(
        0.5, gt=0.0, le=30.0, description="each request of a task move (export, import) must answer within this time"
    )
    cpu_period_s: float = Field(1.0, gt=0.0, le=60.0, description="how often the stack's CPU load heats the sim")
    vmax_period_s: float = Field(0.2, gt=0.0, le=10.0, description="how often nu_MAX is sent to the DMA")
    offload_republish_s: float = Field(1.0, gt=0.0, le=60.0, description="the offload decision is re-sent this often")
    pi3_cpu_scale: float = Field(
        6.0,
        gt=0.0,
        le=100.0,
        description="simulated HAL: a Pi 3 core is this many times slower than one core of this machine on the "
        "stack's work (see docs/resource-manager.md 'Heating the simulated Pi'); load = sum(cpu%) * scale / 4 cores",
    )
    pi3_cores: int = Field(4, ge=1, le=64, description="cores of the Raspberry Pi 3 (4 x Cortex-A53)")
