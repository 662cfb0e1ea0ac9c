"""Offload policy: trigger, hysteresis, failover and resume."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from deepnncar.resources.offload import OffloadParams, OffloadPolicy


def _policy(hysteresis: float = 2.0) -> OffloadPolicy:
    return OffloadPolicy(OffloadParams(trigger_c=70.0, hysteresis_c=hysteresis))


def test_offload_at_trigger_and_return_below_band() -> None:
    p = _policy()
    assert p.update(69.9, "Fog1", True) == "onboard"
    assert p.update(70.0, "Fog1", True) == "offloaded"
    assert p.device == "Fog1"
    assert p.last_transition is not None and p.last_transition.state == "offloaded"
    assert p.update(69.0, "Fog1", True) == "offloaded"  # inside the hysteresis band: stay
    assert p.last_transition is None
    assert p.update(68.1, "Fog1", True) == "offloaded"
    assert p.update(67.9, "Fog1", True) == "onboard"
    assert p.device is None
    assert p.last_transition is not None and p.last_transition.device == "Fog1"
    assert p.update(69.5, "Fog1", True) == "onboard"  # must reach the trigger again


def test_zero_hysteresis_is_the_papers_rule() -> None:
    p = _policy(hysteresis=0.0)
    assert p.update(70.5, "Fog1", True) == "offloaded"
    assert p.update(69.99, "Fog1", True) == "onboard"


def test_no_device_or_bad_link_keeps_task_onboard() -> None:
    p = _policy()
    assert p.update(75.0, None, True) == "onboard"
    assert p.update(75.0, "Fog1", False) == "onboard"
    assert p.update(75.0, "Fog1", True) == "offloaded"


def test_failover_and_resume_when_still_hot() -> None:
    p = _policy()
    assert p.update(72.0, "Fog1", True) == "offloaded"
    assert p.update(72.0, "Fog1", False) == "onboard"  # link down: back on board at once
    assert p.last_transition is not None and "failover" in p.last_transition.reason
    assert p.update(72.0, "Fog1", False) == "onboard"  # still down
    # healthy again and still in the hot band (below the trigger, above the return threshold): resume
    assert p.update(69.0, "Fog2", True) == "offloaded"
    assert p.device == "Fog2"


def test_no_resume_after_failover_once_cooled() -> None:
    p = _policy()
    p.update(72.0, "Fog1", True)
    p.update(72.0, "Fog1", False)
    assert p.update(66.0, "Fog1", False) == "onboard"  # cooled down on board meanwhile
    assert p.update(69.0, "Fog1", True) == "onboard"  # the normal trigger applies again
    assert p.update(70.0, "Fog1", True) == "offloaded"


def test_stays_on_its_device_while_offloaded() -> None:
    p = _policy()
    p.update(71.0, "Fog1", True)
    assert p.update(71.0, "Fog2", True) == "offloaded"
    assert p.device == "Fog1"


def test_nan_forecast_changes_nothing() -> None:
    p = _policy()
    p.update(71.0, "Fog1", True)
    assert p.update(float("nan"), "Fog1", True) == "offloaded"


def test_params_validate() -> None:
    assert OffloadParams().trigger_c == 70.0
    with pytest.raises(ValidationError):
        OffloadParams(trigger_c=120.0)
    with pytest.raises(ValidationError):
        OffloadParams(unknown=1)  # type: ignore[call-arg]
