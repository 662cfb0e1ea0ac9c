"""The simulator's thermal model (deepnncar/sim/thermal.py) against the real Pi 3's log: fit tau, R and the ambient,
overlay simulated and real temperature, and measure the sensor's steps, its scatter and the drop at offload switches.

    .venv/bin/python scripts/thermal_vs_real.py [--csv data/real-car/rpi3-thermal.csv] [--from-row 200]
        [--json docs/rm/thermal_fit.json] [--png docs/rm/thermal_vs_real.png]

The model is driven by the logged CPU % (one row = one monitoring period, --period-s), started at the first real
reading and run free (no correction from later readings). P_idle and P_full stay as configured (only R·P and the
ambient are identifiable from temperature and CPU % alone); tau, R and T_amb are fitted by least squares on the rows
from --from-row on. The first rows are a cold start whose rise the CPU % does not explain, so they are left out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from deepnncar.lab.forecaster_train import read_authors_log
from deepnncar.sim.thermal import Thermal, ThermalParams, quantise_reading

SWITCH_ROWS = 10  # rows after an offload switch that are compared
# the model's parameters before this comparison (R, tau and P from estimates for a Pi 3, ambient 25 °C)
PRE_FIT = {"ambient_c": 25.0, "r_k_per_w": 14.0, "tau_s": 200.0, "p_idle_w": 1.5, "p_full_w": 4.0}


def simulate(params: ThermalParams, t0_c: float, cpu_load: np.ndarray, period_s: float) -> np.ndarray:
    """Temperature after each row, row i's load held over the period that ends at row i."""
    thermal = Thermal(params, t0_c)
    out = np.empty(len(cpu_load))
    out[0] = t0_c
    for i in range(1, len(cpu_load)):
        out[i] = thermal.step(period_s, float(cpu_load[i]))
    return out


def fit(base: ThermalParams, temp: np.ndarray, load: np.ndarray, period_s: float) -> ThermalParams:
    """Least-squares tau, R and T_amb of the free-running model (P_idle, P_full from `base`)."""

    def params_of(v: np.ndarray) -> ThermalParams:
        return base.model_copy(update={"tau_s": float(v[0]), "r_k_per_w": float(v[1]), "ambient_c": float(v[2])})

    def residual(v: np.ndarray) -> np.ndarray:
        return simulate(params_of(v), float(temp[0]), load, period_s) - temp

    x0 = np.array([base.tau_s, base.r_k_per_w, base.ambient_c])
    sol = least_squares(residual, x0, bounds=([period_s / 10, 1.0, -20.0], [20_000.0, 100.0, 60.0]))
    return params_of(sol.x)


def sensor_step_c(temp: np.ndarray) -> float:
    """The reading's resolution: the step that puts the distinct readings on one grid (they are rounded to 0.1)."""
    levels = np.unique(temp)
    best, best_err = 0.0, np.inf
    for step in np.arange(0.30, 0.80, 0.0002):
        k = np.round((levels - levels[0]) / step)
        phase = np.mean(levels - step * k)
        err = float(np.max(np.abs(levels - (phase + step * k))))
        if err < best_err:
            best, best_err = float(step), err
    return best


def scatter_c(temp: np.ndarray, step_c: float) -> float:
    """Row-to-row scatter on a slowly varying signal, less the quantisation: var(ΔT) ≈ 2·(σ² + q²/12)."""
    var = float(np.var(np.diff(temp))) / 2.0 - step_c**2 / 12.0
    return float(np.sqrt(max(var, 0.0)))


def switch_response(temp: np.ndarray, offloaded: np.ndarray) -> dict[str, list[float]]:
    """Mean temperature relative to the row before the switch, for the SWITCH_ROWS rows after each switch,
    per direction (switches closer than SWITCH_ROWS to the next one are skipped)."""
    switches = np.flatnonzero(np.diff(offloaded.astype(int)) != 0) + 1
    out: dict[str, list[float]] = {}
    for name, new_state in (("to_offloaded", 1), ("to_onboard", 0)):
        curves = []
        for k, s in enumerate(switches):
            nxt = switches[k + 1] if k + 1 < len(switches) else len(temp)
            if offloaded[s] == new_state and nxt - s >= SWITCH_ROWS and s + SWITCH_ROWS <= len(temp):
                curves.append(temp[s - 1 : s + SWITCH_ROWS] - temp[s - 1])
        out[name] = [round(float(v), 3) for v in np.mean(curves, axis=0)] if curves else []
        out[f"n_{name}"] = [len(curves)]
    return out


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def plot(
    path: Path,
    rows: np.ndarray,
    real: np.ndarray,
    sims: dict[str, np.ndarray],
    offloaded: np.ndarray,
    cpu: np.ndarray,
    zoom_from: int,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        3, 2, figsize=(14, 7), sharex="col", gridspec_kw={"height_ratios": [4, 1.4, 1], "width_ratios": [1.4, 1]}
    )
    for col, sel in enumerate((slice(None), rows >= zoom_from)):
        ax, ax_cpu, ax_off = axes[:, col]
        ax.plot(rows[sel], real[sel], color="tab:blue", lw=1.0, label="real Pi 3 (0.54 °C steps)")
        for (label, sim), colour in zip(sims.items(), ("tab:gray", "tab:orange"), strict=False):
            ax.plot(rows[sel], sim[sel], color=colour, lw=1.0, ls="--", label=label)
        ax.set_ylabel("temperature (°C)")
        ax.grid(alpha=0.3)
        ax_cpu.plot(rows[sel], cpu[sel], color="tab:green", lw=0.6)
        ax_cpu.set_ylabel("CPU %")
        ax_off.step(rows[sel], offloaded[sel].astype(int), where="post", color="tab:red")
        ax_off.set_yticks([0, 1], ["0", "1"])
        ax_off.set_ylabel("Offloading")
        ax_off.set_xlabel("row of rpi3-thermal.csv (one monitoring period)")
    axes[0, 0].legend(loc="lower right", fontsize=8)
    axes[0, 0].set_title("whole log (simulation driven by the logged CPU %, free-running)")
    axes[0, 1].set_title(f"offload cycles (rows {zoom_from}-)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--csv", type=Path, default=Path("data/real-car/rpi3-thermal.csv"))
    parser.add_argument("--period-s", type=float, default=30.0, help="seconds per row (the paper's monitor period)")
    parser.add_argument("--from-row", type=int, default=200, help="first row of the fit (after the cold start)")
    parser.add_argument("--zoom-from", type=int, default=1400)
    parser.add_argument("--json", type=Path, default=Path("docs/rm/thermal_fit.json"))
    parser.add_argument("--png", type=Path, default=Path("docs/rm/thermal_vs_real.png"))
    args = parser.parse_args()

    samples = read_authors_log(args.csv, args.period_s)
    temp = np.array([s.temperature_c for s in samples])
    cpu = np.array([s.cpu_percent for s in samples])
    offloaded = np.array([s.offloaded for s in samples])
    rows = np.arange(1, len(samples) + 1)
    sel = rows >= args.from_row
    load = cpu / 100.0

    base = ThermalParams(**PRE_FIT, sensor_step_c=0.0)
    configured = ThermalParams()
    fitted = fit(base, temp[sel], load[sel], args.period_s)
    step = sensor_step_c(temp)
    flat = (rows >= args.from_row) & (rows < 1440)  # before the offload cycles: steady driving
    sim_default = simulate(base, float(temp[sel][0]), load[sel], args.period_s)
    sim_fitted = simulate(fitted, float(temp[sel][0]), load[sel], args.period_s)
    sim_fitted_q = np.array([quantise_reading(t, step) for t in sim_fitted])
    one_step = np.array(
        [
            Thermal(fitted, float(t)).step(args.period_s, float(u))
            for t, u in zip(temp[sel][:-1], load[sel][1:], strict=True)
        ]
    )
    result = {
        "command": "python scripts/thermal_vs_real.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()),
        "rows": len(samples),
        "fit_rows": int(sel.sum()),
        "period_s": args.period_s,
        "pre_fit": base.model_dump(),
        "configured": configured.model_dump(),
        "fitted": {**fitted.model_dump(), "sensor_step_c": round(step, 4)},
        "steady_state_c": {
            "fitted_idle": fitted.steady_state_c(0.0),
            "fitted_full": fitted.steady_state_c(1.0),
            "fitted_at_mean_cpu": fitted.steady_state_c(float(load[sel].mean())),
        },
        "free_run_rmse_c": {
            "pre_fit": rmse(sim_default, temp[sel]),
            "fitted": rmse(sim_fitted, temp[sel]),
            "configured": rmse(simulate(configured, float(temp[sel][0]), load[sel], args.period_s), temp[sel]),
            "fitted_quantised": rmse(sim_fitted_q, temp[sel]),
        },
        "one_step_rmse_c": {
            "fitted_model": rmse(one_step, temp[sel][1:]),
            "persistence": rmse(temp[sel][:-1], temp[sel][1:]),
        },
        "sensor_step_c": step,
        "row_scatter_c": {
            "real_steady_rows": scatter_c(temp[flat], step),
            "note": "sqrt(var(dT)/2 - q^2/12) on the rows before the offload cycles",
        },
        "mean_cpu_percent": {
            "offloaded": float(cpu[offloaded].mean()),
            "onboard_during_cycles": float(cpu[(rows >= 1440) & ~offloaded].mean()),
        },
        "switch_response_c": {
            "real": switch_response(temp, offloaded),
            "fitted_model": switch_response(np.concatenate([temp[~sel], sim_fitted]), offloaded),
        },
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    pre = f"sim, before the fit (tau {base.tau_s:g} s, R {base.r_k_per_w:g} K/W, T_amb {base.ambient_c:g} °C)"
    sims = {
        pre: sim_default,
        f"sim, fitted (tau {fitted.tau_s:.0f} s, R {fitted.r_k_per_w:.1f} K/W, T_amb {fitted.ambient_c:.1f} °C), "
        f"quantised": sim_fitted_q,
    }
    plot(args.png, rows[sel], temp[sel], sims, offloaded[sel], cpu[sel], args.zoom_from)
    print(
        json.dumps(
            {k: result[k] for k in ("fitted", "free_run_rmse_c", "one_step_rmse_c", "sensor_step_c", "row_scatter_c")},
            indent=1,
        )
    )
    print(f"wrote {args.json}, {args.png}")


if __name__ == "__main__":
    main()
