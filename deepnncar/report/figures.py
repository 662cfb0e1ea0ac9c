"""The report's PNG figures (matplotlib, Agg): axes labelled with units, the paper's numbers marked in black."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from deepnncar.atomic import atomic_path

COLOURS = {"cv": "tab:green", "lec": "tab:brown", "fw": "tab:red", "dw": "tab:blue", "simplex": "tab:purple"}
LABELS = {"cv": "CV", "lec": "LEC", "fw": "FW", "dw": "DW", "simplex": "simplex"}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _horizontal() -> dict[str, Any]:
    """boxplot's horizontal switch: `orientation` from matplotlib 3.10, `vert` before (deprecated after)."""
    import matplotlib

    major, minor = (int(x) for x in matplotlib.__version__.split(".")[:2])
    return {"orientation": "horizontal"} if (major, minor) >= (3, 10) else {"vert": False}


def _save(fig: Any, path: Path) -> Path:
    """Write atomically: a half-written PNG never replaces a good one."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def oot_bars(
    path: Path,
    speeds: Sequence[float],
    ours: Mapping[str, Sequence[Mapping[str, float] | None]],
    paper: Mapping[str, Sequence[float]],
    title: str,
    paper_speeds: Sequence[float],
    ylabel: str = "out-of-track occurrences",
    digits: int = 1,
) -> Path:
    """Grouped bars of our mean per strategy and speed with min-max error bars over seeds; the paper's as black
    marks at the same position. `ours` cells are {"mean", "min", "max"} (None: not run)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    names = list(ours)
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(speeds))
    for k, name in enumerate(names):
        cells = list(ours[name])
        vals = np.array([np.nan if c is None else c["mean"] for c in cells])
        lo = np.array([0.0 if c is None else c["mean"] - c["min"] for c in cells])
        hi = np.array([0.0 if c is None else c["max"] - c["mean"] for c in cells])
        pos = x + (k - (len(names) - 1) / 2) * width
        bars = ax.bar(
            pos,
            vals,
            width,
            color=COLOURS.get(name, "grey"),
            label=f"{LABELS.get(name, name)} (ours)",
            yerr=np.vstack([lo, hi]),
            error_kw={"elinewidth": 0.8, "capsize": 2, "ecolor": "0.3"},
        )
        ax.bar_label(bars, labels=["" if np.isnan(v) else f"{v:.{digits}f}" for v in vals], fontsize=6, padding=1)
        if name in paper:
            ref = dict(zip(paper_speeds, paper[name], strict=True))
            ys = [ref.get(round(s, 2), np.nan) for s in speeds]
            ax.scatter(pos, ys, marker="_", s=220, linewidths=2.5, color="black", zorder=3)
    if paper:
        ax.scatter([], [], marker="_", s=220, linewidths=2.5, color="black", label="paper (same position)")
    ax.set_xticks(x, [f"{s:.2f}" for s in speeds])
    ax.set_xlabel("set speed (m/s; DW: its ceiling)")
    ax.set_ylabel(ylabel)
    ax.set_title(title + " (bars: mean over seeds, whiskers: min-max)", fontsize=9)
    ax.grid(axis="y", alpha=0.4)
    ax.legend(fontsize=7, ncol=3, loc="best")
    return _save(fig, path)


def horizontal_boxes(
    path: Path,
    data: Mapping[str, Sequence[float]],
    xlabel: str,
    title: str,
    paper_marks: Mapping[str, float] | None = None,
    paper_band: tuple[float, float] | None = None,
    band_label: str = "",
) -> Path:
    """One horizontal box per strategy (as the paper's speed and T_R figures); paper means as black diamonds."""
    plt = _plt()
    names = [n for n in data if len(data[n]) > 0]
    fig, ax = plt.subplots(figsize=(7.5, 0.6 + 0.55 * max(len(names), 1)))
    if names:
        box = ax.boxplot(
            [list(data[n]) for n in names],
            patch_artist=True,
            widths=0.5,
            flierprops={"marker": "x", "markersize": 3},
            **_horizontal(),
        )
        for patch, n in zip(box["boxes"], names, strict=True):
            patch.set_facecolor(COLOURS.get(n, "lightgrey"))
            patch.set_alpha(0.5)
        ax.set_yticks(range(1, len(names) + 1), [LABELS.get(n, n) for n in names])
        for i, n in enumerate(names, start=1):
            if paper_marks and n in paper_marks:
                ax.scatter(
                    [paper_marks[n]],
                    [i],
                    marker="D",
                    color="black",
                    zorder=3,
                    label="paper mean" if i == 1 or "paper mean" not in ax.get_legend_handles_labels()[1] else None,
                )
    if paper_band is not None:
        ax.axvspan(*paper_band, color="grey", alpha=0.15, label=band_label)
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="x", alpha=0.4)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def marks(
    path: Path,
    values: Mapping[str, Mapping[str, Sequence[float]]],
    xlabel: str,
    title: str,
    paper_marks: Mapping[str, float] | None = None,
) -> Path:
    """T_R percentiles per strategy when only p50/p99 are known (no samples for a box)."""
    plt = _plt()
    names = list(values)
    fig, ax = plt.subplots(figsize=(7.5, 0.6 + 0.55 * max(len(names), 1)))
    for i, n in enumerate(names, start=1):
        ax.scatter(
            values[n].get("p50", []),
            [i] * len(values[n].get("p50", [])),
            marker="o",
            color=COLOURS.get(n, "grey"),
            label="p50 (ours)" if i == 1 else None,
        )
        ax.scatter(
            values[n].get("p99", []),
            [i] * len(values[n].get("p99", [])),
            marker="^",
            color=COLOURS.get(n, "grey"),
            label="p99 (ours)" if i == 1 else None,
        )
        if paper_marks and n in paper_marks:
            ax.scatter([paper_marks[n]], [i], marker="D", color="black", label="paper mean" if i == 1 else None)
    ax.set_yticks(range(1, len(names) + 1), [LABELS.get(n, n) for n in names])
    ax.set_xlabel(xlabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="x", alpha=0.4)
    ax.legend(fontsize=8)
    return _save(fig, path)


def grouped_bars(
    path: Path,
    groups: Sequence[str],
    series: Mapping[str, Sequence[float | None]],
    paper: Mapping[str, Sequence[float | None]],
    ylabel: str,
    title: str,
    ylim: tuple[float, float] | None = None,
) -> Path:
    """Bars per group for each series; the paper's value for that series as a black mark."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    names = list(series)
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(groups))
    cmap = plt.get_cmap("tab10")
    for k, name in enumerate(names):
        pos = x + (k - (len(names) - 1) / 2) * width
        vals = [np.nan if v is None else v for v in series[name]]
        ax.bar(pos, vals, width, color=COLOURS.get(name, cmap(k)), label=f"{LABELS.get(name, name)} (ours)")
        if name in paper:
            ref = [np.nan if v is None else v for v in paper[name]]
            ax.scatter(pos, ref, marker="_", s=260, linewidths=2.5, color="black", zorder=3)
    if paper:
        ax.scatter([], [], marker="_", s=260, linewidths=2.5, color="black", label="paper")
    ax.set_xticks(x, list(groups))
    ax.set_ylabel(ylabel)
    if ylim:
        ax.set_ylim(*ylim)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.4)
    ax.legend(fontsize=8, ncol=3)
    return _save(fig, path)


def forecast(
    path: Path, t: np.ndarray, actual: np.ndarray, predicted: np.ndarray, mape: float, paper_mape: float
) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    ax.plot(t, actual, color="tab:red", label="actual")
    ax.plot(t, predicted, color="tab:blue", label="forecast")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("temperature (°C)")
    ax.set_title(f"temperature forecast vs actual: MAPE {mape:.2f} % (paper {paper_mape:.2f} %)", fontsize=10)
    ax.grid(alpha=0.4)
    ax.legend(fontsize=8)
    return _save(fig, path)


def temperature_offload(
    path: Path, t: np.ndarray, temperature: np.ndarray, offloaded: np.ndarray, trigger_c: float
) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    ax.plot(t, temperature, color="tab:blue", label="temperature")
    ax.axhline(trigger_c, color="black", linestyle="--", linewidth=1, label=f"paper trigger {trigger_c:.0f} °C")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("temperature (°C)")
    ax2 = ax.twinx()
    ax2.step(t, offloaded.astype(int), where="post", color="tab:red", label="RL offloaded")
    ax2.set_yticks([0, 1], ["onboard", "offloaded"])
    ax2.set_ylim(-0.1, 1.4)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper left")
    ax.set_title("temperature and offload state over time", fontsize=10)
    return _save(fig, path)
