"""One bus hop between two processes over ipc (small message, 320x240x3 image): p50/p99 in µs.

.venv/bin/python scripts/bench_messaging.py --n 3000
"""

from __future__ import annotations

import argparse

from deepnncar.lab.hops import measure_hops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=3000, help="messages of each kind")
    args = parser.parse_args()
    result = measure_hops(args.n)
    for kind, s in result.items():
        print(
            f"{kind:>16}: n={s['n']} lost={s['lost']} p50={s['p50_us']:.0f} µs p99={s['p99_us']:.0f} µs "
            f"mean={s['mean_us']:.0f} µs"
        )


if __name__ == "__main__":
    main()
