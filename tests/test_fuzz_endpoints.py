"""Socket fuzzing, CI-sized (scripts/fuzz_endpoints.py runs thousands per endpoint for every actor).

The actors that touch the car (GPIO), decide (DMA), buffer (MBA) and steer safely (OpenCV), the desk-client link,
the resource manager, and the fog server (`deepnncar fog`) are each fuzzed alone on every endpoint they use, the
CurveZMQ tcp ones as an allow-listed client: none crashes, each keeps heartbeating (the fog server: answers a ping),
every bad message is counted, and neither the PWM the car receives nor the DMA's commands ever leave the car's
ranges.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from deepnncar.lab.fuzz import BAD_KINDS, GOOD_KINDS, fuzz_actor, fuzz_message, is_rejected_by_codec
from deepnncar.messages import SPECS


def test_generator_bad_kinds_are_rejected_and_good_ones_accepted() -> None:
    rng = np.random.default_rng(8)
    for msg_type in SPECS:
        for kind in BAD_KINDS:
            for _ in range(5):
                assert is_rejected_by_codec(fuzz_message(msg_type, kind, rng, 3), msg_type), (msg_type, kind)
        for kind in GOOD_KINDS:
            assert not is_rejected_by_codec(fuzz_message(msg_type, kind, rng, 3), msg_type), (msg_type, kind)


@pytest.mark.stack
@pytest.mark.parametrize("actor", ["gpio", "dma", "mba", "cv", "link", "rm", "fog"])
def test_actor_survives_fuzzing_on_every_endpoint(actor: str, tmp_path: Path) -> None:
    base = Path(tempfile.mkdtemp(prefix="dnc-fz-"))  # ipc paths must stay short
    try:
        r = fuzz_actor(actor, per_endpoint=400, seed=8, base=base, log_path=tmp_path / "actor.log")
    finally:
        shutil.rmtree(base, ignore_errors=True)
    log = (tmp_path / "actor.log").read_text()[-3000:]
    assert r.alive and r.exit_code == 0, log
    assert r.heartbeats_after > 0, "stopped heartbeating after the fuzz"
    assert "Traceback" not in log
    sent_bad = sum(e.sent_bad for e in r.endpoints)
    assert r.rejected > 0, "bad messages were not counted"
    assert r.rejected <= sent_bad + 5, (r.rejected, sent_bad)
    assert r.pwm_out_of_range == 0 and r.commands_out_of_range == 0
    if actor == "gpio":
        assert r.pwm_seen > 0
        assert r.rejected >= 0.9 * sent_bad  # a paced scalar stream: nearly every bad message arrives and is counted
    if actor == "dma":
        assert r.commands_seen > 0
    if actor == "link":
        assert r.commands_seen > 0, "the link stopped sending its control to the DMA"
        tcp = next(e for e in r.endpoints if e.endpoint == "link.command")
        assert tcp.sent_bad > 0  # through CURVE, as an allow-listed desk client
    if actor == "fog":
        # a REP server answers every bad request with "bad request" (tcp, CURVE: nothing is dropped on the way)
        assert r.rejected == sent_bad, (r.rejected, sent_bad)
