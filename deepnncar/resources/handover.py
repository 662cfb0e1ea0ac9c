"""Moving the RL task between processes: the agent's state and its Q-table as `rl_control` message content.

Pure: values in, values out. `QLearningAgent.state()` gives plain ints/bools; here they become the optional fields
of `AgentState` (the base of the `rl_control` / `rl_control_reply` messages), and the Q-table (q, visits) its two
arrays.
The table travels only while the agent learns (it changes); when exploiting, both sides hold the same shipped
file, and a SHA-256 digest of q proves it (the receiver refuses a digest that differs from its own table).
"""

from __future__ import annotations

import hashlib

import numpy as np

from deepnncar.messages import EMPTY_TABLE, EMPTY_VISITS, AgentState
from deepnncar.rl.agent import QLearningAgent

STATE_KEYS = (
    "w_index",
    "nu_index",
    "nu_max_index",
    "prev_state",
    "prev_action",
    "run_steps",
    "run_updates",
    "updates",
    "decisions",
    "learning",
    "shape",
)


def table_digest(q: np.ndarray) -> str:
    """SHA-256 (hex) of the Q-values, little-endian float64, C order: equal digests mean equal tables."""
    return hashlib.sha256(np.ascontiguousarray(q, dtype="<f8").tobytes()).hexdigest()


def export_agent(agent: QLearningAgent, with_table: bool | None = None) -> AgentState:
    """The agent's state; the table travels when `with_table` (default: while learning)."""
    fields = dict(agent.state())
    if fields["prev_state"] is None:
        fields["prev_action"] = -1
    send = agent.learning if with_table is None else with_table
    return AgentState(
        **fields,
        table_digest=table_digest(agent.table.q),
        q=np.ascontiguousarray(agent.table.q, dtype="<f8") if send else EMPTY_TABLE,
        visits=np.ascontiguousarray(agent.table.visits, dtype="<i8") if send else EMPTY_VISITS,
    )


def import_agent(agent: QLearningAgent, received: AgentState) -> None:
    """Load what export_agent produced into `agent`; ValueError (nothing changed) if it does not fit."""
    fields = {k: getattr(received, k) for k in STATE_KEYS}
    missing = [k for k in STATE_KEYS if fields[k] is None and k != "prev_state"]
    if missing:
        raise ValueError(f"agent state is missing {', '.join(missing)}")
    q, visits = received.q, received.visits
    shape = agent.table.q.shape
    if q.size:
        if q.shape != shape or visits.shape != shape:
            raise ValueError(f"Q-table of shape {q.shape} does not fit this agent's {shape}")
        if not np.all(np.isfinite(q)) or np.any(visits < 0):
            raise ValueError("Q-table holds non-finite values or negative visit counts")
    elif received.table_digest != table_digest(agent.table.q):
        raise ValueError("Q-table digest differs from this side's table and no table was sent")
    previous = agent.state()
    agent.load_state(fields)  # validates; raises before anything changed
    if q.size:
        try:
            agent.table.q[...] = q
            agent.table.visits[...] = visits
        except Exception:
            agent.load_state(previous)
            raise
        agent.invalidate_cache()
