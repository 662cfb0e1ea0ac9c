"""The Q-table of the dynamic-weighted simplex strategy and its discretisation (paper section 'The Learning Approach').

State s = (W_L, ν, θ_L, θ_C) with W_C = 1 − W_L, each an index on a fixed grid; 9 actions ΔW_L × Δν.
Every read and every write goes through the same integer index tuple (Discretisation.state_index), so what is
learned is what is used — the original code wrote under one key shape and read under another.
"""

from __future__ import annotations

import itertools
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepnncar.atomic import atomic_path
from deepnncar.errors import UserError

FORMAT_VERSION = 1
_GRID_KEYS = ("w_levels", "nu_levels", "theta_lec_levels", "theta_cv_levels", "actions")
_GRID_ATOL = 1e-9


def _grid(start: float, step: float, n: int, decimals: int) -> tuple[float, ...]:
    return tuple(round(start + i * step, decimals) for i in range(n))


@dataclass(frozen=True)
class Discretisation:
    """The paper's grid. Levels are ascending; actions are (ΔW_L, Δν) pairs; the NOP action is (0, 0)."""

    w_levels: tuple[float, ...]  # W_L, 21 levels 0..1 step 0.05
    nu_levels: tuple[float, ...]  # ν throttle duty %, 41 levels 15.58..15.62 step 0.001
    theta_lec_levels: tuple[float, ...]  # θ_L steering duty %, 11 levels 10..20 step 1
    theta_cv_levels: tuple[float, ...]  # θ_C steering duty %, {10, 15, 20}
    actions: tuple[tuple[float, float], ...]  # (ΔW_L, Δν)

    @classmethod
    def paper(cls) -> Discretisation:
        """Exactly the paper's discretisation (section 'The Learning Approach', Table 'actionspace')."""
        dws = (0.05, -0.05, 0.0)
        dnus = (0.001, -0.001, 0.0)
        return cls(
            w_levels=_grid(0.0, 0.05, 21, 2),
            nu_levels=_grid(15.58, 0.001, 41, 3),
            theta_lec_levels=_grid(10.0, 1.0, 11, 1),
            theta_cv_levels=(10.0, 15.0, 20.0),
            actions=tuple((dw, dnu) for dw in dws for dnu in dnus),
        )

    def __post_init__(self) -> None:
        for name in ("w_levels", "nu_levels", "theta_lec_levels", "theta_cv_levels"):
            levels = getattr(self, name)
            if len(levels) < 1 or any(b <= a for a, b in itertools.pairwise(levels)):
                raise ValueError(f"Discretisation.{name} must be non-empty and strictly ascending")
        if not self.actions:
            raise ValueError("Discretisation.actions is empty")

    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        """(n_w, n_nu, n_thl, n_thc, n_actions)."""
        return (
            len(self.w_levels),
            len(self.nu_levels),
            len(self.theta_lec_levels),
            len(self.theta_cv_levels),
            len(self.actions),
        )

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def nop_action(self) -> int:
        return self.actions.index((0.0, 0.0))

    def action_steps(self) -> tuple[tuple[int, int], ...]:
        """Each action as (index step in W_L, index step in ν), assuming uniform W_L and ν grids."""
        dw = self.w_levels[1] - self.w_levels[0] if len(self.w_levels) > 1 else 1.0
        dnu = self.nu_levels[1] - self.nu_levels[0] if len(self.nu_levels) > 1 else 1.0
        return tuple((round(a / dw), round(b / dnu)) for a, b in self.actions)

    # Nearest-level lookups. Values outside a grid map to its end (the transition is clipped there too).
    def w_index(self, w_lec: float) -> int:
        return _nearest(self.w_levels, w_lec)

    def nu_index(self, speed_pwm: float) -> int:
        return _nearest(self.nu_levels, speed_pwm)

    def theta_lec_index(self, theta_lec: float) -> int:
        return _nearest(self.theta_lec_levels, theta_lec)

    def theta_cv_index(self, theta_cv: float) -> int:
        return _nearest(self.theta_cv_levels, theta_cv)

    def state_index(
        self, w_lec: float, speed_pwm: float, theta_lec: float, theta_cv: float
    ) -> tuple[int, int, int, int]:
        """The one key shape used for reads and writes alike."""
        return (
            self.w_index(w_lec),
            self.nu_index(speed_pwm),
            self.theta_lec_index(theta_lec),
            self.theta_cv_index(theta_cv),
        )

    def state_values(self, index: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
        """(W_L, ν, θ_L, θ_C) of a state index."""
        iw, inu, ithl, ithc = index
        return self.w_levels[iw], self.nu_levels[inu], self.theta_lec_levels[ithl], self.theta_cv_levels[ithc]

    def arrays(self) -> dict[str, np.ndarray]:
        """The grid as float64 arrays (what a saved table carries)."""
        return {
            "w_levels": np.asarray(self.w_levels, dtype=np.float64),
            "nu_levels": np.asarray(self.nu_levels, dtype=np.float64),
            "theta_lec_levels": np.asarray(self.theta_lec_levels, dtype=np.float64),
            "theta_cv_levels": np.asarray(self.theta_cv_levels, dtype=np.float64),
            "actions": np.asarray(self.actions, dtype=np.float64).reshape(-1, 2),
        }

    def matches(self, arrays: dict[str, np.ndarray]) -> str | None:
        """None if `arrays` describe this grid, else what differs."""
        mine = self.arrays()
        for key in _GRID_KEYS:
            theirs = arrays[key]
            if theirs.shape != mine[key].shape:
                return f"{key} has shape {theirs.shape}, expected {mine[key].shape}"
            if not np.allclose(theirs, mine[key], rtol=0.0, atol=_GRID_ATOL):
                return f"{key} differs from this discretisation"
        return None


def _nearest(levels: tuple[float, ...], value: float) -> int:
    """Index of the level nearest to value (ties go to the lower level); clipped to the grid's ends."""
    n = len(levels)
    if n == 1 or value <= levels[0]:
        return 0
    if value >= levels[-1]:
        return n - 1
    step = (levels[-1] - levels[0]) / (n - 1)
    i = int((value - levels[0]) / step + 0.5 - 1e-9)
    # Grids here are uniform; the two checks below make the lookup exact for any ascending grid near i.
    while i > 0 and abs(levels[i - 1] - value) <= abs(levels[i] - value):
        i -= 1
    while i < n - 1 and abs(levels[i + 1] - value) < abs(levels[i] - value):
        i += 1
    return i


@dataclass
class QTable:
    """Q-values and visit counts, both of shape discretisation.shape. visits[s, a] counts Bellman updates of (s, a)."""

    discretisation: Discretisation
    q: np.ndarray  # float64
    visits: np.ndarray  # int64

    @classmethod
    def zeros(cls, discretisation: Discretisation | None = None) -> QTable:
        d = discretisation or Discretisation.paper()
        return cls(d, np.zeros(d.shape, dtype=np.float64), np.zeros(d.shape, dtype=np.int64))

    def __post_init__(self) -> None:
        shape = self.discretisation.shape
        if self.q.shape != shape or self.visits.shape != shape:
            raise ValueError(f"QTable arrays must have shape {shape}, got q {self.q.shape}, visits {self.visits.shape}")

    def copy(self) -> QTable:
        return QTable(self.discretisation, self.q.copy(), self.visits.copy())

    def visited_states(self) -> np.ndarray:
        """Boolean (n_w, n_nu, n_thl, n_thc): states with at least one updated action."""
        return self.visits.sum(axis=-1) > 0

    def coverage(self) -> float:
        """Visited state-action pairs / all state-action pairs."""
        return float(np.count_nonzero(self.visits)) / float(self.visits.size)

    def greedy_actions(self) -> np.ndarray:
        """int8 (n_w, n_nu, n_thl, n_thc): best action among those tried in each state, −1 where none was tried."""
        masked = np.where(self.visits > 0, self.q, -np.inf)
        best = np.argmax(masked, axis=-1).astype(np.int8)
        best[~self.visited_states()] = -1
        return best


def save_qtable(path: Path, table: QTable) -> None:
    """Write the table atomically as an npz carrying the discretisation (temp file in the same dir, fsync, replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = dict(table.discretisation.arrays())
    payload["q"] = np.ascontiguousarray(table.q, dtype=np.float64)
    payload["visits"] = np.ascontiguousarray(table.visits, dtype=np.int64)
    payload["format_version"] = np.asarray(FORMAT_VERSION, dtype=np.int64)
    with atomic_path(path) as tmp, tmp.open("wb") as f:  # a file, not a name: numpy would append .npz to a name
        np.savez_compressed(f, **payload)  # type: ignore[arg-type]


def load_qtable(path: Path, discretisation: Discretisation | None = None) -> QTable:
    """Read a table saved by save_qtable; refuse (UserError naming the file) anything else.

    `discretisation` is the grid the caller will use (default: the paper's); a table made for another is refused.
    """
    path = Path(path)
    where = str(path)
    expected = discretisation or Discretisation.paper()
    if not path.is_file():
        raise UserError(where, "Q-table file not found")
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as npz:
            for key in (*_GRID_KEYS, "q", "visits", "format_version"):
                if key not in npz.files:
                    raise UserError(where, f"not a Q-table: missing array {key!r}")
                arrays[key] = npz[key]
    except UserError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise UserError(where, f"truncated or corrupt Q-table ({type(exc).__name__}: {exc})") from None
    if arrays["format_version"].shape != () or int(arrays["format_version"]) != FORMAT_VERSION:
        raise UserError(where, f"Q-table format {arrays['format_version']!r}, this version reads {FORMAT_VERSION}")
    for key in _GRID_KEYS:
        if arrays[key].dtype.kind != "f":
            raise UserError(where, f"{key} has dtype {arrays[key].dtype}, expected float")
    mismatch = expected.matches(arrays)
    if mismatch is not None:
        raise UserError(where, f"Q-table was made for another discretisation: {mismatch}")
    q, visits = arrays["q"], arrays["visits"]
    if q.shape != expected.shape:
        raise UserError(where, f"q has shape {q.shape}, expected {expected.shape}")
    if visits.shape != expected.shape:
        raise UserError(where, f"visits has shape {visits.shape}, expected {expected.shape}")
    if q.dtype.kind != "f" or visits.dtype.kind not in "iu":
        raise UserError(where, f"q must be float and visits integer, got {q.dtype} and {visits.dtype}")
    if not np.all(np.isfinite(q)):
        raise UserError(where, "q holds non-finite values")
    if np.any(visits < 0):
        raise UserError(where, "visits holds negative counts")
    return QTable(expected, q.astype(np.float64), visits.astype(np.int64))
