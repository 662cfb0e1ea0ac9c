"""How the fault harness judges GPIO's neutral (deepnncar/lab/faults.py), on made-up observations: by the gap its
watchdog saw between two commands, not by when the killed actor was back."""

from __future__ import annotations

from types import SimpleNamespace

from deepnncar.lab.faults import FaultResult, Observed, command_gap


def act(t_applied: float, reason: str = "command", seen_after_s: float = 0.002) -> Observed:
    msg = SimpleNamespace(type="actuation", t_applied=t_applied, reason=reason, neutral=reason != "command")
    return Observed(t_applied + seen_after_s, msg)


def test_the_gap_runs_from_gpios_last_command_before_the_fault() -> None:
    # commands every 33 ms up to 9.99 s, the fault at 10.00, the replacement's first command applied at 10.185 and
    # observed at 10.208 (the observer woke late): the actor was back 0.208 s after the fault, GPIO went 0.195 s
    # without a command
    acts = [act(9.9 + 0.033 * i) for i in range(4)] + [act(10.185, seen_after_s=0.023), act(10.218)]
    gap, t_end = command_gap(acts, t_fault=10.0, t_back=10.208)
    assert gap is not None and abs(gap - (10.185 - 9.999)) < 1e-9
    assert t_end == 10.185
    r = FaultResult("kill", "camera", 10.0, rejoin_s=0.208, command_gap_s=gap)
    assert r.neutral_in_time(0.20)  # no neutral, none due: the watchdog (0.20 s) never lapsed
    assert not FaultResult("kill", "camera", 10.0, command_gap_s=0.31).neutral_in_time(0.25)  # due, none came


def test_a_neutral_counts_against_the_bound_and_stops_count_as_commands() -> None:
    acts = [act(9.98), act(10.02, "stop"), act(10.4, "stop"), act(10.5)]
    gap, _ = command_gap(acts, t_fault=10.0, t_back=10.5)
    assert gap is not None and abs(gap - 0.38) < 1e-9  # the stops fed the watchdog
    assert FaultResult("kill", "cv", 10.0, neutral_s=0.02, command_gap_s=gap).neutral_in_time(0.25)
    assert not FaultResult("kill", "dma", 10.0, neutral_s=0.3, command_gap_s=0.1).neutral_in_time(0.25)


def test_no_command_since_the_fault_lasts_until_the_actor_was_back() -> None:
    acts = [act(9.99), act(10.2, "watchdog")]
    gap, t_end = command_gap(acts, t_fault=10.0, t_back=10.9)
    assert gap is not None and abs(gap - 0.91) < 1e-9 and t_end == 10.9
    assert command_gap([act(10.1)], t_fault=10.0, t_back=10.1)[0] is None  # nothing before the fault: unknown
    assert not FaultResult("kill", "world", 10.0).neutral_in_time(1.0)  # neither a neutral nor a gap: not in time
