"""Training of the temperature forecaster (paper, 'Temperature Forecasting'): the paper's 2-layer MLP (20 and 40
neurons) trained with torch on logged samples, exported for torch-free inference (`forecaster.Forecaster`).

Also `simulate_thermal_log`: hours of monitoring samples generated in lockstep from the simulator's thermal model
under varied CPU-load profiles, with offload on/off episodes (offloading the RL task removes part of the load).

torch is imported inside `train_forecaster` only, so the simulator and the data-set code work without it.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from deepnncar.errors import UserError
from deepnncar.resources.forecaster import (
    DEFAULT_FEATURES,
    Forecaster,
    ForecasterMeta,
    clip_changes,
    feature_vector,
    history_needed,
)
from deepnncar.resources.monitor import ResourceSample, read_samples
from deepnncar.sim.thermal import quantise_reading

PAPER_HIDDEN = (20, 40)  # paper: "2-layer DNN with 20 and 40 neurons"
PAPER_EPOCHS = 200  # paper: "trained the model for 200 epochs"
POST_SWITCH_ROWS = 10  # the rows after an offload switch, where the forecast matters
LOSSES = ("mse", "l1")


# ----------------------------------------------------------------------------------------------------------------
# data set


@dataclass(frozen=True)
class Dataset:
    """Forecast pairs: inputs at t, the temperature change until t + horizon, and what is needed to plot them."""

    x: np.ndarray  # (n, n_features) raw features
    delta_c: np.ndarray  # (n,) T(t + horizon) − T(t)
    t_s: np.ndarray  # (n,) time of the target
    temperature_c: np.ndarray  # (n,) T(t)
    offloaded: np.ndarray  # (n,) offload state during the forecast window
    switched: np.ndarray  # (n,) the offload state changes at t (window state ≠ state of the interval before t)
    since_switch: np.ndarray  # (n,) periods from the last offload switch to the target (1 = the first row after)

    def __len__(self) -> int:
        return len(self.delta_c)

    @property
    def actual_c(self) -> np.ndarray:
        return self.temperature_c + self.delta_c

    def slice(self, sl: slice) -> Dataset:
        return Dataset(
            self.x[sl],
            self.delta_c[sl],
            self.t_s[sl],
            self.temperature_c[sl],
            self.offloaded[sl],
            self.switched[sl],
            self.since_switch[sl],
        )

    @staticmethod
    def concat(parts: Sequence[Dataset], n_features: int) -> Dataset:
        if not parts:
            e = np.zeros(0)
            return Dataset(np.zeros((0, n_features)), e, e, e, e.astype(bool), e.astype(bool), e)
        return Dataset(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("x", "delta_c", "t_s", "temperature_c", "offloaded", "switched", "since_switch")
            )
        )


AUTHORS_LOG_COLUMNS = ("Sequence", "Temperature", "CPU", "Offloading")


def read_authors_log(path: str | Path, period_s: float = 30.0) -> list[ResourceSample]:
    """The paper authors' resource log (data/real-car/rpi3-thermal.csv: Sequence, Temperature °C, CPU %,
    Offloading 0/1; one row per monitoring period, no time column) as samples `period_s` apart."""
    where = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            if tuple(reader.fieldnames or ()) != AUTHORS_LOG_COLUMNS:
                raise UserError(where, f"columns must be {', '.join(AUTHORS_LOG_COLUMNS)}")
            rows = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise UserError(where, f"cannot read the log: {e}") from e
    samples = []
    for line, row in enumerate(rows, start=2):
        at = f"{where}:{line}"
        try:
            seq, off = int(row["Sequence"]), int(row["Offloading"])
            temp, cpu = float(row["Temperature"]), float(row["CPU"])
        except (TypeError, ValueError) as e:
            raise UserError(at, f"not a number: {e}") from e
        if off not in (0, 1):
            raise UserError(at, f"Offloading must be 0 or 1, got {off}")
        raw = {"t_s": seq * period_s, "cpu_percent": cpu, "temperature_c": temp, "offloaded": bool(off)}
        samples.append(ResourceSample.from_dict(raw, at))
    if any(b.t_s <= a.t_s for a, b in itertools.pairwise(samples)):
        raise UserError(where, "Sequence must increase from row to row")
    return samples


def read_log(path: str | Path, period_s: float = 30.0) -> list[ResourceSample]:
    """A monitoring log: the authors' CSV (*.csv, rows `period_s` apart) or our JSON lines."""
    if Path(path).suffix.lower() == ".csv":
        return read_authors_log(path, period_s)
    return read_samples(path)


def sample_period_s(samples: Sequence[ResourceSample]) -> float:
    """The log's sampling period: the median spacing of its samples."""
    t = np.array([s.t_s for s in samples])
    d = np.diff(t)
    d = d[d > 0]
    if len(d) == 0:
        raise ValueError("need at least two samples at distinct times to find the sampling period")
    return float(np.median(d))


def build_dataset(
    samples: Sequence[ResourceSample], horizon_s: float, period_s: float, features: Sequence[str] = DEFAULT_FEATURES
) -> Dataset:
    """Pair each sample with the one `horizon_s` later (within a quarter period) in one log.

    The offload input is the state in the interval right after t (the next sample's flag): that is the state the
    RM has just chosen, which the forecast assumes persists."""
    samples = sorted(samples, key=lambda s: s.t_s)
    t = np.array([s.t_s for s in samples])
    tol = 0.25 * period_s
    max_gap = 2.5 * period_s
    back = history_needed(features)
    last_switch = -np.inf
    rows, delta, t_target, temp, off, switched, since = [], [], [], [], [], [], []
    for i, cur in enumerate(samples):
        if i > 0 and cur.offloaded != samples[i - 1].offloaded:
            last_switch = cur.t_s
        j = int(np.searchsorted(t, cur.t_s + horizon_s - tol))
        if j >= len(samples) or j <= i or abs(t[j] - cur.t_s - horizon_s) > tol:
            continue
        state = samples[i + 1].offloaded
        rows.append(feature_vector(features, samples[max(0, i + 1 - back) : i + 1], state, max_gap))
        switch_t = samples[i + 1].t_s if state != cur.offloaded else last_switch
        since.append(round((samples[j].t_s - switch_t) / period_s) + 1 if math.isfinite(switch_t) else np.inf)
        delta.append(samples[j].temperature_c - cur.temperature_c)
        t_target.append(samples[j].t_s)
        temp.append(cur.temperature_c)
        off.append(state)
        switched.append(state != cur.offloaded)
    if not rows:
        return Dataset.concat([], len(features))
    return Dataset(
        np.array(rows),
        np.array(delta),
        np.array(t_target),
        np.array(temp),
        np.array(off, dtype=bool),
        np.array(switched, dtype=bool),
        np.array(since, dtype=float),
    )


def mape_percent(actual: np.ndarray, predicted: np.ndarray) -> float:
    """Mean absolute percentage error (the paper's metric), in %."""
    actual = np.asarray(actual, float)
    return float(np.mean(np.abs(predicted - actual) / np.abs(actual)) * 100.0)


# ----------------------------------------------------------------------------------------------------------------
# training


@dataclass(frozen=True)
class TrainReport:
    n_train: int
    n_test: int
    mape_percent: float  # held-out MAPE of the model
    persistence_mape_percent: float  # held-out MAPE of "T(t + horizon) = T(t)", the baseline to beat
    n_switches: int  # held-out pairs where the offload state changes at t
    switch_mape_percent: float | None  # held-out MAPE on those pairs (None without any)
    n_after_switch: int  # held-out pairs whose target lies in the POST_SWITCH_ROWS rows from an offload switch on
    after_switch_mape_percent: float | None
    after_switch_persistence_mape_percent: float | None
    rmse_c: float
    max_abs_error_c: float
    epochs: int
    final_train_loss: float

    def as_dict(self) -> dict[str, Any]:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


def train_forecaster(
    train_logs: Sequence[Sequence[ResourceSample]],
    test_logs: Sequence[Sequence[ResourceSample]] | None = None,
    *,
    holdout_fraction: float = 0.2,
    horizon_s: float = 30.0,
    epochs: int = PAPER_EPOCHS,
    hidden: Sequence[int] = PAPER_HIDDEN,
    features: Sequence[str] = DEFAULT_FEATURES,
    activation: str = "relu",
    learning_rate: float = 3e-3,
    weight_decay: float = 0.0,
    batch_size: int = 32,
    seed: int = 0,
    loss_name: str = "mse",
    output_step_c: float = 0.0,
    change_clip_c: float = 0.0,
    extra_train_logs: Sequence[Sequence[ResourceSample]] = (),
    trained_on: str = "",
) -> tuple[Forecaster, TrainReport, Dataset]:
    """Train the MLP on `train_logs`; report on `test_logs`, or, without them, on the pairs of the last
    `holdout_fraction` of each training log's samples, in time order (no future sample leaks into training).
    `extra_train_logs` (e.g. simulated hours) only add training pairs. loss_name "l1" fits the median, the
    minimiser of the MAPE; output_step_c > 0 snaps forecasts to the sensor's grid; change_clip_c > 0 clips the
    temp_change_K inputs. Returns (model, report, test)."""
    import torch

    if loss_name not in LOSSES:
        raise ValueError(f"loss must be one of {list(LOSSES)}")
    all_logs = list(train_logs) + list(test_logs or [])
    period = float(np.median([sample_period_s(log) for log in all_logs]))
    train, test = split_train_test(train_logs, test_logs, holdout_fraction, horizon_s, period, features)
    if extra_train_logs:
        train = Dataset.concat(
            [train, *(build_dataset(log, horizon_s, period, features) for log in extra_train_logs)], len(features)
        )
    if len(train) < 10 or len(test) < 1:
        raise ValueError(
            f"too little data: {len(train)} training and {len(test)} test pairs (need samples {horizon_s:g} s apart)"
        )

    train_x = clip_changes(train.x, features, change_clip_c)
    x_mean, x_std = train_x.mean(axis=0), train_x.std(axis=0)
    x_std = np.where(x_std > 1e-9, x_std, 1.0)  # a constant input (e.g. never offloaded) stays usable
    y_mean, y_std = float(train.delta_c.mean()), float(max(train.delta_c.std(), 1e-6))

    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    net = _mlp(torch, len(features), hidden, activation)
    xs = torch.tensor((train_x - x_mean) / x_std, dtype=torch.float32)
    ys = torch.tensor((train.delta_c - y_mean) / y_std, dtype=torch.float32)[:, None]
    opt = torch.optim.AdamW(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    loss_fn = torch.nn.functional.l1_loss if loss_name == "l1" else torch.nn.functional.mse_loss
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs, 1))
    loss = torch.tensor(float("nan"))
    for _ in range(epochs):
        perm = torch.randperm(len(xs), generator=gen)
        for k in range(0, len(xs), batch_size):
            idx = perm[k : k + batch_size]
            opt.zero_grad()
            loss = loss_fn(net(xs[idx]), ys[idx])
            loss.backward()
            opt.step()
        sched.step()

    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    weights = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in linears]
    meta = ForecasterMeta(
        features=tuple(features),
        x_mean=x_mean,
        x_std=x_std,
        y_mean=y_mean,
        y_std=y_std,
        horizon_s=horizon_s,
        sample_period_s=period,
        activation=activation,
        output_step_c=output_step_c,
        change_clip_c=change_clip_c,
        trained_on=trained_on,
    )
    model = Forecaster(meta, weights)
    report = evaluate(model, test, n_train=len(train), epochs=epochs, final_train_loss=float(loss.item()))
    model = Forecaster(ForecasterMeta(**{**meta.__dict__, "metrics": report.as_dict()}), weights)
    return model, report, test


def split_train_test(
    train_logs: Sequence[Sequence[ResourceSample]],
    test_logs: Sequence[Sequence[ResourceSample]] | None,
    holdout_fraction: float,
    horizon_s: float,
    period: float,
    features: Sequence[str],
) -> tuple[Dataset, Dataset]:
    """(train, test) pairs: test from test_logs, else the pairs that start in the last holdout_fraction of each
    log's samples; training pairs end before that point."""

    def build(log: Sequence[ResourceSample]) -> Dataset:
        return build_dataset(log, horizon_s, period, features)

    if test_logs:
        return (
            Dataset.concat([build(log) for log in train_logs], len(features)),
            Dataset.concat([build(log) for log in test_logs], len(features)),
        )
    trains, tests = [], []
    for log in train_logs:
        times = sorted(s.t_s for s in log)
        t_cut = times[min(len(times) - 1, round(len(times) * (1.0 - holdout_fraction)))]
        data = build(log)
        t_start = data.t_s - horizon_s
        trains.append(data.slice(slice(0, int(np.sum(data.t_s < t_cut)))))
        tests.append(data.slice(slice(int(np.searchsorted(t_start, t_cut - 0.25 * period)), None)))
    return Dataset.concat(trains, len(features)), Dataset.concat(tests, len(features))


def evaluate(
    model: Forecaster, test: Dataset, *, n_train: int = 0, epochs: int = 0, final_train_loss: float = float("nan")
) -> TrainReport:
    """The model's figures on `test`, with persistence ("T stays the same") on the same pairs."""
    predicted = test.temperature_c + model.predict_delta(test.x)
    err = predicted - test.actual_c
    after = test.since_switch <= POST_SWITCH_ROWS

    def on(mask: np.ndarray, values: np.ndarray) -> float | None:
        return mape_percent(test.actual_c[mask], values[mask]) if mask.any() else None

    return TrainReport(
        n_train=n_train,
        n_test=len(test),
        mape_percent=mape_percent(test.actual_c, predicted),
        persistence_mape_percent=mape_percent(test.actual_c, test.temperature_c),
        n_switches=int(test.switched.sum()),
        switch_mape_percent=on(test.switched, predicted),
        n_after_switch=int(after.sum()),
        after_switch_mape_percent=on(after, predicted),
        after_switch_persistence_mape_percent=on(after, test.temperature_c),
        rmse_c=float(np.sqrt(np.mean(err**2))),
        max_abs_error_c=float(np.max(np.abs(err))),
        epochs=epochs,
        final_train_loss=final_train_loss,
    )


def _mlp(torch: Any, n_in: int, hidden: Sequence[int], activation: str) -> Any:
    act = torch.nn.Tanh if activation == "tanh" else torch.nn.ReLU
    layers: list[Any] = []
    width = n_in
    for h in hidden:
        layers += [torch.nn.Linear(width, h), act()]
        width = h
    layers.append(torch.nn.Linear(width, 1))
    return torch.nn.Sequential(*layers)


def plot_predictions(
    path: str | Path, model: Forecaster, test: Dataset, report: TrainReport, max_points: int = 1000
) -> None:
    """PNG of predicted vs actual temperature on the held-out pairs (the paper's figure 'NNtemperatureOffloading'),
    with the offload state underneath."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(test), max_points)
    sub = test.slice(slice(0, n))
    predicted = sub.temperature_c + model.predict_delta(sub.x)
    fig, (ax, ax_off) = plt.subplots(2, 1, figsize=(10, 5), sharex=True, gridspec_kw={"height_ratios": [4, 1]})
    idx = np.arange(n)
    ax.plot(idx, sub.actual_c, label="actual", color="tab:blue", lw=1.2)
    ax.plot(idx, predicted, label=f"forecast {model.horizon_s:g} s ahead", color="tab:orange", lw=1.0, ls="--")
    ax.set_ylabel("temperature (°C)")
    ax.set_title(
        f"held-out: MAPE {report.mape_percent:.3f} % over {report.n_test} predictions "
        f"(persistence {report.persistence_mape_percent:.3f} %)"
    )
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    ax_off.step(idx, sub.offloaded.astype(int), where="post", color="tab:red")
    ax_off.set_yticks([0, 1], ["on board", "on fog"])
    ax_off.set_xlabel("prediction")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(out)


# ----------------------------------------------------------------------------------------------------------------
# simulated data


class _ThermalLike(Protocol):
    def step(self, dt_s: float, cpu_load: float) -> float: ...


def _default_thermal(t0_c: float) -> _ThermalLike:
    from deepnncar.sim.thermal import Thermal, ThermalParams

    return Thermal(ThermalParams(), t0_c)


def simulate_thermal_log(
    hours: float,
    seed: int = 0,
    *,
    period_s: float = 30.0,
    dt_s: float = 1.0,
    trigger_c: float = 70.0,
    hysteresis_c: float = 1.0,
    t0_c: float | None = None,
    sensor_noise_c: float = 0.1,
    cpu_noise_percent: float = 1.5,
    sensor_step_c: float = 0.0,
    segment_s: tuple[float, float] = (60.0, 900.0),
    thermal_factory: Callable[[float], _ThermalLike] | None = None,
) -> list[ResourceSample]:
    """Monitoring samples every `period_s` from the thermal model stepped every `dt_s`, for `hours`.

    The load is a sequence of segments (`segment_s`, default 1-15 min) at random levels from idle to full (the
    DW strategy on a Pi 3 is heavy), with per-second jitter. Offload episodes come in three regimes, one per
    20-minute block: a thermostat like the RM (offload when the measured temperature reaches trigger_c, return
    below trigger_c − hysteresis_c, decided at monitoring ticks), random on/off episodes, or never. Offloading
    removes the RL task's share of the load (20-40 % of full load, drawn per segment). Readings carry sensor
    noise and are quantised to `sensor_step_c` (0 = exact); cpu_percent is the mean load over the interval, with
    noise. Everything is driven by
    `numpy.random.default_rng(seed)`.
    """
    rng = np.random.default_rng(seed)
    factory = thermal_factory or _default_thermal
    temp = float(t0_c if t0_c is not None else rng.uniform(40.0, 60.0))
    thermal = factory(temp)
    steps_per_tick = max(1, round(period_s / dt_s))
    n_ticks = int(hours * 3600.0 / (steps_per_tick * dt_s))
    block_ticks = max(1, round(1200.0 / period_s))

    seg_left, base, drop, jitter = 0.0, 0.5, 0.3, 0.0
    offloaded, regime, episode_left = False, "thermostat", 0.0
    measured = temp
    samples = []
    for tick in range(n_ticks):
        if tick % block_ticks == 0:
            regime = str(rng.choice(["thermostat", "thermostat", "random", "never"]))
            episode_left = 0.0
        offloaded, episode_left = _offload_decision(
            regime, offloaded, episode_left, measured, trigger_c, hysteresis_c, period_s, rng
        )
        load_sum = 0.0
        for _ in range(steps_per_tick):
            if seg_left <= 0.0:
                seg_left = float(rng.uniform(*segment_s))
                base = _segment_level(rng)
                drop = float(rng.uniform(0.2, 0.4))
            seg_left -= dt_s
            jitter = 0.9 * jitter + float(rng.normal(0.0, 0.02))  # AR(1): the pipeline's load wanders
            load = min(1.0, max(0.0, base - (drop if offloaded else 0.0) + jitter))
            temp = thermal.step(dt_s, load)
            load_sum += load
        measured = quantise_reading(temp + float(rng.normal(0.0, sensor_noise_c)), sensor_step_c)
        cpu = min(100.0, max(0.0, load_sum / steps_per_tick * 100.0 + float(rng.normal(0.0, cpu_noise_percent))))
        samples.append(
            ResourceSample(
                t_s=(tick + 1) * steps_per_tick * dt_s,
                cpu_percent=round(cpu, 2),
                temperature_c=round(measured, 3),
                offloaded=offloaded,
            )
        )
    return samples


def _segment_level(rng: np.random.Generator) -> float:
    kind = rng.choice(["idle", "medium", "heavy"], p=[0.2, 0.35, 0.45])
    lo, hi = {"idle": (0.02, 0.2), "medium": (0.3, 0.7), "heavy": (0.75, 1.0)}[str(kind)]
    return float(rng.uniform(lo, hi))


def _offload_decision(
    regime: str,
    offloaded: bool,
    episode_left: float,
    measured_c: float,
    trigger_c: float,
    hysteresis_c: float,
    period_s: float,
    rng: np.random.Generator,
) -> tuple[bool, float]:
    if regime == "never":
        return False, 0.0
    if regime == "thermostat":
        if offloaded:
            return measured_c >= trigger_c - hysteresis_c, 0.0
        return measured_c >= trigger_c, 0.0
    episode_left -= period_s
    if episode_left <= 0.0:
        offloaded = not offloaded
        episode_left = float(rng.uniform(120.0, 600.0))
    return offloaded, episode_left
