"""The top-level configuration: YAML in configs/, validated on load (types, ranges, unknown keys rejected).

Each component owns the pydantic model of its own parameters; this module composes them and turns any problem
into one UserError line naming the file and the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from deepnncar import paths
from deepnncar.actuation import ActuationParams
from deepnncar.errors import UserError
from deepnncar.hal.car.params import CarHalParams
from deepnncar.lane_detection import LaneDetectionParams
from deepnncar.link import LinkParams
from deepnncar.resources.rm_params import RmRuntimeParams
from deepnncar.rl.agent import QLearningParams
from deepnncar.sim.latency import DEFAULT_PIPELINE_COLUMNS
from deepnncar.sim.params import SimParams
from deepnncar.simplex import FixedWeightedParams, SimplexParams
from deepnncar.web.params import WebParams

StrategyName = Literal["cv", "lec", "simplex", "fw", "dw"]
STRATEGIES: tuple[str, ...] = ("cv", "lec", "simplex", "fw", "dw")


class RunParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mode: Literal["autonomous", "data-collection", "livestream"] = Field(
        "autonomous", description="operating mode at start (paper 'Operating Modes'); the client can switch it"
    )
    strategy: StrategyName = Field("cv", description="who steers: cv, lec, simplex, fw (theta_F), dw (theta_D)")
    track: str = Field("track1", description="simulated track: a name in configs/tracks/ or a path")
    speed_mps: float = Field(0.30, ge=0.0, le=1.0, description="set speed nu chosen by the supervisor, m/s")
    laps: int | None = Field(None, ge=1, le=10_000, description="stop after this many laps (simulated HAL)")
    cycles: int | None = Field(None, ge=1, le=100_000_000, description="stop after this many decision cycles")
    duration_s: float | None = Field(60.0, gt=0, le=86_400, description="stop after this long")
    seed: int = Field(0, ge=0, description="seed of the simulated world")


class RuntimeParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    tick_deadline_s: float = Field(0.2, gt=0, le=5, description="DMA waits this long for the sampling tick reply")
    controller_deadline_s: float = Field(
        0.15, gt=0, le=5, description="DMA waits this long for each controller reply (LEC, OpenCV)"
    )
    rl_deadline_s: float = Field(0.1, gt=0, le=5, description="DMA waits this long for the RL reply")
    heartbeat_period_s: float = Field(0.2, gt=0, le=5, description="each actor's heartbeat period")
    heartbeat_timeout_s: float = Field(2.0, gt=0, le=30, description="an actor silent this long is restarted")
    restart_backoff_s: tuple[float, float] = Field(
        (0.1, 5.0), description="restart delay: first, and the cap it doubles up to"
    )
    startup_timeout_s: float = Field(20.0, gt=0, le=300, description="all actors must heartbeat within this time")
    status_period_s: float = Field(0.5, gt=0, le=60, description="live status line refresh")
    supervisor_wake_s: float = Field(
        0.1, ge=0, le=0.4, description="the supervisor takes in heartbeats and feeds this often (0: on every message)"
    )
    frame_slots: int = Field(
        16, ge=4, le=256, description="slots of the camera's shared-memory frame ring (a frame lives slots/fps s)"
    )
    rl_join: bool = Field(
        True, description="dw: ask the local RL actor together with the controllers (rl.join), not after them"
    )
    process_start: Literal["zygote", "spawn"] = Field(
        "zygote", description="actors forked from a preloaded zygote, or each spawned as a fresh interpreter"
    )


class LockstepParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    frame_rate_hz: float = Field(30.0, gt=0, le=240, description="camera rate (paper 'Sensors': 30 FPS)")
    pipeline_time_ms: dict[str, float] = Field(
        {"cv": 84.0, "lec": 87.0, "simplex": 126.0, "fw": 126.0, "dw": 130.0},
        description=(
            "T_R charged as actuation delay per strategy, ms (paper 'Inference Times' on the RPi3: CV 84, LEC 87, "
            "FW 126, DW 130; simplex runs both controllers, so it is charged like FW)"
        ),
    )

    pipeline_time: Literal["measured", "constant"] = Field(
        "measured",
        description=(
            "measured: each cycle's T_R replayed from the real car's log (pipeline_time_file, docs/simulator.md); "
            "constant: pipeline_time_ms every cycle"
        ),
    )
    pipeline_time_file: str = Field(
        "data/real-car/pipeline.csv", description="per-cycle T_R (ms) measured on the real DeepNNCar's RPi3"
    )
    pipeline_time_columns: dict[str, str] = Field(
        DEFAULT_PIPELINE_COLUMNS, description="the file's column per strategy (SS, CNN, AMSimplex, RLSimplex)"
    )
    hold_pipeline_time: bool = Field(
        False,
        description=(
            "simulated HAL in real time (deepnncar up): GPIO holds each command until its cycle's sampled T_R has "
            "passed since the tick, so the stack runs at the Pi's timing"
        ),
    )

    @model_validator(mode="after")
    def _check(self) -> LockstepParams:
        for key in ("pipeline_time_ms", "pipeline_time_columns"):
            table = getattr(self, key)
            if set(table) != set(STRATEGIES):
                raise ValueError(f"{key} needs exactly the strategies {list(STRATEGIES)}")
        if any(not 0 <= v <= 2000 for v in self.pipeline_time_ms.values()):
            raise ValueError("pipeline_time_ms values must be within [0, 2000]")
        self.pipeline_time_file = str(paths.resolve_shipped(self.pipeline_time_file))
        return self


class OptoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    wheel_diameter_m: float = Field(0.080, gt=0, le=1, description="wheel diameter (original code: 80 mm)")
    pulses_per_rev: int = Field(1, ge=1, le=1000, description="opto-coupler pulses per wheel revolution (original: 1)")
    debounce_us: int = Field(2000, ge=0, le=1_000_000, description="ignore pulses closer than this (debounce)")
    timeout_s: float = Field(1.0, gt=0, le=10, description="speed reads 0 after this long with no pulse (original)")
    window: int = Field(1, ge=1, le=32, description="pulse intervals averaged into one speed reading")
    publish_rate_hz: float = Field(20.0, gt=0, le=1000, description="how often the measured speed is published")


class LecParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    model: str = Field("models/lec.onnx", description="ONNX model of the speed-aware DAVE-II (paper 'LEC Controller')")
    backend: Literal["auto", "onnxruntime", "opencv"] = Field("auto", description="inference runtime")

    @model_validator(mode="after")
    def _resolve(self) -> LecParams:
        self.model = str(paths.resolve_shipped(self.model))
        return self


class RlParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    qtable: str = Field("qtables/dw-track1.npz", description="Q-table the RL actor exploits (paper 'Exploitation')")
    learning: bool = Field(False, description="keep learning while driving (exploration) instead of exploiting")
    agent: QLearningParams = QLearningParams()

    @model_validator(mode="after")
    def _resolve(self) -> RlParams:
        self.qtable = str(paths.resolve_shipped(self.qtable))
        return self


class Config(BaseModel):
    model_config = ConfigDict(extra="forbid")

    hal: Literal["sim", "car"] = Field("sim", description="which body: the simulated car or the real one")
    run: RunParams = RunParams()
    runtime: RuntimeParams = RuntimeParams()
    actuation: ActuationParams = ActuationParams()
    lane_detection: LaneDetectionParams = LaneDetectionParams()
    lockstep: LockstepParams = LockstepParams()
    opto: OptoParams = OptoParams()
    sim: SimParams = SimParams()
    lec: LecParams = LecParams()
    rl: RlParams = RlParams()
    simplex: SimplexParams = SimplexParams()
    fw: FixedWeightedParams = FixedWeightedParams()
    car: CarHalParams = CarHalParams()
    rm: RmRuntimeParams = RmRuntimeParams()  # resource manager (docs/resource-manager.md)
    link: LinkParams = LinkParams()  # desk client link (docs/client.md)
    web: WebParams = WebParams()  # web dashboard (docs/web.md)

    def image_dims(self) -> dict[str, int]:
        """The camera's frame size, which the image messages' shape follows (deepnncar.messages)."""
        if self.hal == "car":
            return {"camera_height": self.car.camera_height, "camera_width": self.car.camera_width}
        return {"camera_height": self.sim.render.height, "camera_width": self.sim.render.width}


def format_validation_error(err: ValidationError) -> str:
    """The first problem of a pydantic error as one line: `key a.b: <problem>` (and how many more)."""
    first = err.errors()[0]
    key = ".".join(str(p) for p in first["loc"]) or "(top level)"
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    more = len(err.errors()) - 1
    suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"key {key}: {msg}{suffix}"


# libyaml's safe loader where PyYAML was built with it (its wheels are): the same documents, parsed about 3x faster
# than the pure-Python one; the config and a track are parsed on the start-up's path (docs/results.md, issue 13)
HAS_LIBYAML = hasattr(yaml, "CSafeLoader")


def parse_yaml(text: str) -> Any:
    """yaml.safe_load, with libyaml's safe loader when it is there (written out, so tests/test_security.py sees it)."""
    if HAS_LIBYAML:
        return yaml.load(text, Loader=yaml.CSafeLoader)
    return yaml.safe_load(text)


def read_yaml(path: Path) -> Any:
    """Parse a YAML file with the safe loader; any problem is one UserError line naming the file."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(str(path), "no such file") from None
    except OSError as exc:
        raise UserError(str(path), f"cannot read: {exc.strerror}") from None
    try:
        return parse_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise UserError(str(path), f"not valid YAML{where}") from None


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set a nested key ("run.speed_mps") in a raw config mapping."""
    node = data
    parts = dotted.split(".")
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise UserError("--set", f"key {dotted}: {part} is not a section")
        node = child
    node[parts[-1]] = value


def build_config(raw: Any, source: str, overrides: dict[str, Any] | None = None) -> Config:
    """Validate a raw mapping (from YAML) with CLI overrides applied on top."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise UserError(source, "top level must be a mapping of sections")
    for key, value in (overrides or {}).items():
        set_key(raw, key, value)
    try:
        return Config.model_validate(raw)
    except ValidationError as exc:
        raise UserError(source, format_validation_error(exc)) from None


def load_config(path: Path | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Load configs/default.yaml (or `path`) and apply overrides given as dotted keys."""
    path = path or paths.configs_dir() / "default.yaml"
    return build_config(read_yaml(path), str(path), overrides)


def resolve_track(name_or_path: str) -> Path:
    """A track name in configs/tracks/, or a path to a track file."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        return candidate
    named = paths.tracks_dir() / f"{name_or_path}.yaml"
    if not named.exists():
        known = sorted(p.stem for p in paths.tracks_dir().glob("*.yaml"))
        raise UserError(f"track {name_or_path}", f"not found (known tracks: {', '.join(known) or 'none'})")
    return named
