"""Fuzz every endpoint of every actor and of the fog server, and print the rejection counts (issues 8 and 15).

    .venv/bin/python scripts/fuzz_endpoints.py [--per-endpoint 3000] [--seed 8] [--actors gpio,dma,...] [--out F.json]

Each actor (and `deepnncar fog`) runs alone against a fuzzer that holds the other side of all its endpoints
(deepnncar.lab.fuzz; the CurveZMQ ones of link and fog as an allow-listed client).
Per endpoint: messages sent (bad ones: random bytes, truncated multipart, wrong version/type, NaN/inf, oversized;
good ones: extreme values, replayed/out-of-order labels). Per actor: its own rejected/handled counts (from its
heartbeat), whether it is still alive and heartbeating, and (GPIO) every PWM the simulated car received, (DMA) every
command it published, checked against the car's duty ranges.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from deepnncar.commands.common import write_json_atomic
from deepnncar.lab.fuzz import FUZZED, fuzz_actor


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--per-endpoint", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=8)
    parser.add_argument("--actors", default=",".join(FUZZED))
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    all_ok = True
    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
        print("| actor | endpoint | role | sent | bad sent | rejected by actor (all) | alive | out of range |")
        print("|---|---|---|---:|---:|---:|---|---:|")
        for actor in args.actors.split(","):
            t0 = time.monotonic()
            r = fuzz_actor(actor, args.per_endpoint, args.seed, Path(tmp), Path(tmp) / "actors.log")
            all_ok &= r.ok and r.commands_out_of_range == 0
            alive = "yes" if r.alive and r.exit_code == 0 else "NO"
            for e in r.endpoints:
                print(
                    f"| {actor} | {e.endpoint} | {e.role} | {e.sent.total()} | {e.sent_bad} | {r.rejected} | "
                    f"{alive} | {r.pwm_out_of_range + r.commands_out_of_range} |"
                )
                rows.append({
                    "actor": actor, "endpoint": e.endpoint, "role": e.role, "sent": dict(e.sent),
                    "sent_total": e.sent.total(), "sent_bad": e.sent_bad,
                })  # fmt: skip
            rows.append({
                "actor": actor, "rejected": r.rejected, "handled": r.handled, "alive": r.alive,
                "exit_code": r.exit_code, "pwm_seen": r.pwm_seen, "pwm_out_of_range": r.pwm_out_of_range,
                "commands_seen": r.commands_seen, "commands_out_of_range": r.commands_out_of_range,
                "seconds": round(time.monotonic() - t0, 1), "notes": r.notes,
            })  # fmt: skip
            sys.stdout.flush()
    print("all actors survived, no out-of-range PWM" if all_ok else "FAILURES above")
    if args.out is not None:
        write_json_atomic(args.out, {"rows": rows, "command": " ".join(sys.argv)})
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
