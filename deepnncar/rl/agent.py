"""The Q-learning agent of the dynamic-weighted simplex strategy (paper sections 'The Learning Approach',
'Exploration', 'Exploitation').

Each cycle: observe the current θ_L, θ_C and lane count; (learning) credit the previous action with
r = ν·(1 − t̂) and a Bellman update; pick the next action (ε-greedy when learning, greedy otherwise); step W_L and ν
on the grid (clipped at its ends); return W_L, W_C = 1 − W_L and ν. Pure: no clocks, sockets or files; randomness
only from the Generator it is given. See docs/strategies.md for the choices the paper leaves open.
"""

from __future__ import annotations

import itertools
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from deepnncar.decision import RlOutput
from deepnncar.errors import UserError
from deepnncar.rl.qtable import QTable
from deepnncar.units import throttle_duty_to_mps

UnvisitedRule = Literal["hold", "nearest", "cautious", "nearest_state"]
StateIndex = tuple[int, int, int, int]


class QLearningParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    alpha: float = Field(
        0.1, gt=0.0, le=1.0, description="alpha, learning rate at the start of a run, paper section 'Exploration'"
    )
    alpha_decay: float = Field(
        0.001,
        ge=0.0,
        le=1.0,
        description="alpha_k = max(alpha_min, alpha/(1 + "
        "alpha_decay·k)), k = updates in this run; paper section 'Exploitation' says only "
        "'a decaying learning rate as the exploration run progressed'",
    )
    alpha_min: float = Field(0.01, ge=0.0, le=1.0, description="floor of the decayed alpha (not in the paper)")
    gamma: float = Field(0.4, ge=0.0, le=1.0, description="gamma, discount factor, paper section 'Exploration'")
    epsilon_start: float = Field(
        1.0, ge=0.0, le=1.0, description="epsilon at the start of an exploration run (epsilon-greedy; not in the paper)"
    )
    epsilon_end: float = Field(0.1, ge=0.0, le=1.0, description="epsilon after epsilon_decay_steps (not in the paper)")
    epsilon_decay_steps: int = Field(
        1000,
        ge=1,
        le=10_000_000,
        description="steps of the linear epsilon decay "
        "within a run; the paper's runs were 1000 exploration steps, section "
        "'Exploration'",
    )
    w_lec_initial: float = Field(
        0.5, ge=0.0, le=1.0, description="W_L at the start of each run (W_C = 1 − W_L), paper section 'Exploration'"
    )
    speed_pwm_initial: float = Field(
        15.60,
        ge=15.0,
        le=16.0,
        description="nu at the start of each run, throttle duty "
        "% (not in the paper; the middle of its [15.58, 15.62] range)",
    )
    t_hat_two_lanes: float = Field(0.0, description="t_hat with both lanes seen, paper eq. 'reward'")
    t_hat_one_lane: float = Field(0.5, description="t_hat with one lane seen, paper eq. 'reward'")
    t_hat_no_lane: float = Field(10.0, description="t_hat with no lane seen (out of track), paper eq. 'reward'")
    reward_speed_curve: list[tuple[float, float]] = Field(
        default_factory=lambda: [(15.58, 0.0), (15.62, 0.65)],
        min_length=2,
        description="(throttle duty %, m/s) points converting the set speed nu to m/s for the reward "
        "r = nu·(1 − t_hat); default: the paper's nu in [15.58, 15.62] % <-> [0, 0.65] m/s, section 'The Learning "
        "Approach'. Pass the car's/simulator's throttle curve here.",
    )
    first_visit_target: bool = Field(
        True,
        description="the first update of a state-action pair sets Q to its target (alpha = 1 once) instead of "
        "moving 10 % from the arbitrary initial 0; not in the paper (its Bellman update always uses alpha)",
    )
    unvisited_rule: UnvisitedRule = Field(
        "hold",
        description="greedy action in a state never updated during exploration: hold (NOP), nearest (the greedy "
        "action of the nearest visited (theta_L, theta_C) at the same W_L, nu; else NOP), cautious (W_L −0.05, "
        "nu −0.001), nearest_state (the greedy action of the nearest visited state over all four coordinates, "
        "in grid steps; else NOP); paper section 'Exploitation' reports out-of-track events there but gives no rule",
    )

    @model_validator(mode="after")
    def _check(self) -> QLearningParams:
        duties = [p[0] for p in self.reward_speed_curve]
        speeds = [p[1] for p in self.reward_speed_curve]
        if any(b <= a for a, b in itertools.pairwise(duties)):
            raise ValueError("reward_speed_curve duties must be strictly increasing")
        if any(b < a for a, b in itertools.pairwise(speeds)):
            raise ValueError("reward_speed_curve speeds must not decrease")
        if self.epsilon_end > self.epsilon_start:
            raise ValueError("epsilon_end must not exceed epsilon_start")
        return self


class QLearningAgent:
    """Tabular Q-learning over the paper's grid. `learning` False = exploitation (greedy, table untouched).

    Counters for the exploration loop: `updates` (Bellman updates, lifetime), `run_steps`/`run_updates` (this run),
    `decisions` (lifetime), `table.visits` (per state-action updates).
    """

    def __init__(self, params: QLearningParams, table: QTable, rng: np.random.Generator, learning: bool) -> None:
        self.params = params
        self.table = table
        self.rng = rng
        d = table.discretisation
        self._d = d
        self._w_levels = d.w_levels
        self._nu_levels = d.nu_levels
        self._n_w = len(d.w_levels)
        self._n_nu = len(d.nu_levels)
        self._steps = d.action_steps()
        self._n_actions = d.n_actions
        self._nop = d.nop_action
        self._cautious = _cautious_action(self._steps, self._nop)
        # Reward speed (m/s) per ν level, precomputed: ν is always on the grid.
        self._speed_mps = tuple(throttle_duty_to_mps(nu, params.reward_speed_curve) for nu in d.nu_levels)
        self._t_hat = (params.t_hat_no_lane, params.t_hat_one_lane, params.t_hat_two_lanes)
        self.updates = 0
        self.decisions = 0
        self._greedy_cache: np.ndarray | None = None
        self._state_updated: np.ndarray | None = None
        self._learning = learning
        self._inu_max = self._n_nu - 1  # the ceiling nu_MAX as a grid index: the band's top unless set_speed_ceiling
        self.unvisited_decisions = 0  # greedy decisions in a state never updated in exploration (lifetime)
        self.reset(params.w_lec_initial, params.speed_pwm_initial)

    # ----- lifecycle -------------------------------------------------------------------------------------------
    @property
    def learning(self) -> bool:
        return self._learning

    @learning.setter
    def learning(self, value: bool) -> None:
        self._learning = value
        self._greedy_cache = None

    def reset(self, w_lec: float | None = None, speed_pwm: float | None = None) -> None:
        """Start a new run at (W_L, ν) (defaults from params). The pending action is dropped without an update."""
        w = self.params.w_lec_initial if w_lec is None else w_lec
        nu = self.params.speed_pwm_initial if speed_pwm is None else speed_pwm
        self._iw = self._d.w_index(w)
        self._inu = min(self._d.nu_index(nu), self._inu_max)
        self._prev_state: StateIndex | None = None
        self._prev_action = -1
        self.run_steps = 0
        self.run_updates = 0

    def set_speed_ceiling(self, nu_max_pwm: float | None) -> None:
        """nu_MAX: the agent never chooses a ν above it (None: the grid's top, the whole throttle band).

        The supervisor's set speed is DW's ceiling, not the speed it drives (paper 'The Learning Approach': the
        agent picks ν itself). Clipping here rather than in the strategy keeps the agent's state ν equal to the ν the
        car drives (docs/strategies.md).
        """
        top = self._n_nu - 1
        if nu_max_pwm is not None:
            below = [i for i, v in enumerate(self._nu_levels) if v <= nu_max_pwm + 1e-9]
            top = below[-1] if below else 0
        self._inu_max = top
        self._inu = min(self._inu, top)

    @property
    def speed_ceiling_pwm(self) -> float:
        return self._nu_levels[self._inu_max]

    def finish(self, lane_count: int) -> None:
        """End a run after its last action (e.g. the car left the track): terminal update, no bootstrap."""
        if self._learning and self._prev_state is not None:
            self._update(self._prev_state, self._prev_action, self.reward(lane_count), 0.0)
        self._prev_state = None
        self._prev_action = -1

    # ----- the per-cycle path -----------------------------------------------------------------------------------
    def decide(self, theta_lec: float, theta_cv: float, lane_count: int) -> RlOutput:
        """This cycle's θ_L, θ_C (duty %) and lane count (0, 1, 2) -> next W_L, W_C, ν."""
        d = self._d
        state = (self._iw, self._inu, d.theta_lec_index(theta_lec), d.theta_cv_index(theta_cv))
        if self._learning:
            row = self.table.q[state].tolist()  # plain floats: 9 of them, faster than numpy reductions
            if self._prev_state is not None:
                prev, prev_action = self._prev_state, self._prev_action
                new_q = self._update(prev, prev_action, self.reward(lane_count), max(row))
                if prev == state:
                    row[prev_action] = new_q
            action = self._epsilon_greedy(row)
            self._prev_state = state
            self._prev_action = action
        else:
            action = self._greedy(state)
        dw, dnu = self._steps[action]
        iw = self._iw + dw
        inu = self._inu + dnu
        self._iw = 0 if iw < 0 else (self._n_w - 1 if iw >= self._n_w else iw)
        self._inu = 0 if inu < 0 else (self._inu_max if inu > self._inu_max else inu)
        self.run_steps += 1
        self.decisions += 1
        w_lec = self._w_levels[self._iw]
        return RlOutput(w_lec=w_lec, w_cv=round(1.0 - w_lec, 10), speed_pwm=self._nu_levels[self._inu])

    def reward(self, lane_count: int) -> float:
        """r = ν·(1 − t̂) for lanes seen now, ν = the set speed chosen by the previous action, in m/s.

        What the next update will credit; the exploration loop reads it for its learning curve."""
        lanes = 0 if lane_count <= 0 else (2 if lane_count >= 2 else 1)
        return self._speed_mps[self._inu] * (1.0 - self._t_hat[lanes])

    def alpha(self) -> float:
        p = self.params
        return max(p.alpha_min, p.alpha / (1.0 + p.alpha_decay * self.run_updates))

    def epsilon(self) -> float:
        p = self.params
        frac = min(1.0, self.run_steps / p.epsilon_decay_steps)
        return p.epsilon_start + (p.epsilon_end - p.epsilon_start) * frac

    def _update(self, s: StateIndex, a: int, reward: float, future: float) -> float:
        """Q(s,a) += α[r + γ·max_a' Q(s',a') − Q(s,a)], given max_a' Q(s',a') (0 when terminal); returns Q(s,a)."""
        key = (*s, a)
        target = reward + self.params.gamma * future
        visits = self.table.visits
        if self.params.first_visit_target and visits[key] == 0:
            new_q = target
        else:
            old = float(self.table.q[key])
            new_q = old + self.alpha() * (target - old)
        self.table.q[key] = new_q
        visits[key] += 1
        self.updates += 1
        self.run_updates += 1
        return new_q

    def _epsilon_greedy(self, row: list[float]) -> int:
        rng = self.rng
        if rng.random() < self.epsilon():
            return int(rng.integers(self._n_actions))
        best_q = max(row)
        best = [i for i, v in enumerate(row) if v == best_q]
        # Random tie-break: an untouched row would otherwise always pick action 0.
        return best[0] if len(best) == 1 else best[int(rng.integers(len(best)))]

    def warm_up(self) -> None:
        """Build now what the first greedy decision would build (the greedy action of every state), so that it is not
        built inside a run's first cycle: 3-8 ms here, against microseconds for a decision (docs/results.md, issue
        13). No decision is made and nothing a decision reads changes. While learning there is nothing to build."""
        if not self._learning and self._greedy_cache is None:
            self._greedy_cache = self._build_greedy_cache()
            self._state_updated = self.table.visited_states()

    def _greedy(self, state: StateIndex) -> int:
        self.warm_up()
        assert self._greedy_cache is not None
        if self._state_updated is not None and not self._state_updated[state]:
            self.unvisited_decisions += 1
        action = int(self._greedy_cache[state])
        return self._nop if action < 0 else action

    def _build_greedy_cache(self) -> np.ndarray:
        """Greedy action per state among actions tried in exploration; unvisited states follow unvisited_rule."""
        best = self.table.greedy_actions()
        rule = self.params.unvisited_rule
        if rule == "cautious":
            best[best < 0] = self._cautious
        elif rule == "nearest":
            best = _borrow_nearest(best, self._d.theta_lec_levels, self._d.theta_cv_levels)
        elif rule == "nearest_state":
            best = _borrow_nearest_state(best)
        return best  # remaining −1 -> NOP

    def invalidate_cache(self) -> None:
        """Call after changing table.q/visits from outside while not learning."""
        self._greedy_cache = None

    # ----- moving the agent between processes ---------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """Plain ints/bools (msgpack/JSON-safe): where the agent is, its pending action and counters.

        The Q-table travels separately (save_qtable or its arrays); the RNG does not travel (the receiver seeds
        its own: exploration randomness need not be continuous, exploitation uses none).
        """
        return {
            "w_index": self._iw,
            "nu_index": self._inu,
            "nu_max_index": self._inu_max,
            "prev_state": None if self._prev_state is None else list(self._prev_state),
            "prev_action": self._prev_action,
            "run_steps": self.run_steps,
            "run_updates": self.run_updates,
            "updates": self.updates,
            "decisions": self.decisions,
            "learning": self._learning,
            "shape": list(self._d.shape),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Inverse of state(); ValueError on anything malformed (it comes from another process)."""
        shape = self._d.shape
        try:
            if list(state["shape"]) != list(shape):
                raise ValueError(f"agent state made for table shape {state['shape']}, this table is {list(shape)}")
            iw, inu = _int(state["w_index"]), _int(state["nu_index"])
            inu_max = _int(state.get("nu_max_index", shape[1] - 1))
            prev = state["prev_state"]
            prev_state = None if prev is None else tuple(_int(v) for v in prev)
            prev_action = _int(state["prev_action"])
            counters = [_int(state[k]) for k in ("run_steps", "run_updates", "updates", "decisions")]
            learning = state["learning"]
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed agent state: {exc!r}") from None
        if not isinstance(learning, bool):
            raise ValueError("agent state 'learning' must be a bool")
        if not (0 <= iw < shape[0] and 0 <= inu <= inu_max < shape[1]):
            raise ValueError(f"agent state indices out of range: w {iw}, nu {inu}, nu_max {inu_max}")
        if prev_state is not None:
            if len(prev_state) != 4 or any(not 0 <= v < n for v, n in zip(prev_state, shape[:4], strict=True)):
                raise ValueError(f"agent state prev_state out of range: {prev_state}")
            if not 0 <= prev_action < shape[4]:
                raise ValueError(f"agent state prev_action out of range: {prev_action}")
        if any(c < 0 for c in counters):
            raise ValueError("agent state counters must be >= 0")
        self._iw, self._inu, self._inu_max = iw, inu, inu_max
        self._prev_state = prev_state
        self._prev_action = prev_action if prev_state is not None else -1
        self.run_steps, self.run_updates, self.updates, self.decisions = counters
        self.learning = learning

    @property
    def w_lec(self) -> float:
        return self._w_levels[self._iw]

    @property
    def speed_pwm(self) -> float:
        return self._nu_levels[self._inu]


def _int(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"expected an int, got {value!r}")
    return int(value)


def _cautious_action(steps: tuple[tuple[int, int], ...], nop: int) -> int:
    """The action lowering both W_L and ν (lean on the safe controller, slow down); NOP if the grid lacks it."""
    for i, (dw, dnu) in enumerate(steps):
        if dw < 0 and dnu < 0:
            return i
    return nop


def _borrow_nearest(
    best: np.ndarray, theta_lec_levels: tuple[float, ...], theta_cv_levels: tuple[float, ...]
) -> np.ndarray:
    """Fill −1 cells with the greedy action of the nearest visited (θ_L, θ_C) cell at the same (W_L, ν).

    Distance is |Δθ_L| + |Δθ_C| in duty %; ties go to the first cell in (θ_C distance, θ_L) order, deterministic.
    """
    n_w, n_nu, n_l, n_c = best.shape
    thl = np.repeat(np.asarray(theta_lec_levels), n_c)
    thc = np.tile(np.asarray(theta_cv_levels), n_l)
    dist = np.abs(thl[:, None] - thl[None, :]) + np.abs(thc[:, None] - thc[None, :])  # (cells, cells)
    order = np.argsort(dist, axis=1, kind="stable")
    flat = best.reshape(n_w, n_nu, n_l * n_c)
    cand = flat[:, :, order]  # (n_w, n_nu, cells, cells) candidates in nearness order
    visited = cand >= 0
    first = np.argmax(visited, axis=-1)
    found = np.take_along_axis(cand, first[..., None], axis=-1)[..., 0]
    found = np.where(visited.any(axis=-1), found, -1)
    out = np.where(flat >= 0, flat, found).astype(np.int8)
    return out.reshape(best.shape)


def _borrow_nearest_state(best: np.ndarray) -> np.ndarray:
    """Fill −1 cells with the greedy action of the nearest visited state over (W_L, ν, θ_L, θ_C), Euclidean in grid
    steps (scipy's exact distance transform; ties as it breaks them, deterministic). The actions are relative
    steps, so one learned where W_L or ν differ still says which way to move."""
    try:
        from scipy.ndimage import distance_transform_edt
    except ImportError as err:  # the car's install has no SciPy (docs/car-setup.md)
        raise UserError("rl.agent.unvisited_rule", "nearest_state needs SciPy: pip install 'deepnncar[sim]'") from err

    unvisited = best < 0
    if unvisited.all() or not unvisited.any():
        return best
    idx = distance_transform_edt(unvisited, return_distances=False, return_indices=True)
    return best[tuple(idx)].astype(np.int8)
