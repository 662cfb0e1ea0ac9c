"""Encode and decode time per message type (µs per call), this tree's codec against an earlier one, side by side.

.venv/bin/python scripts/bench_codec.py --ref /tmp/ref-src --out docs/codec-bench.json

--ref is a source tree of the earlier codec (e.g. `git archive <commit> | tar -x -C /tmp/ref-src`): its codec took
(type, fields, arrays) and checked them against messaging/schemas.py. Both codecs run in child processes, in turns
(ref, this, ref, this), on the same content (fields and arrays made here, from the declarations, seed 0), and each
figure is the fastest of the rounds: a ratio measured in one run on one machine, not an absolute speed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CAMERA = {"camera_height": 240, "camera_width": 320}


def make_content(path: Path) -> None:
    """Fields and arrays for every message type, from this tree's declarations (deepnncar.messages)."""
    from deepnncar.lab.fuzz import valid_arrays, valid_fields
    from deepnncar.messages import SPECS

    rng = np.random.default_rng(0)
    out = {}
    for name, sch in sorted(SPECS.items()):
        arrays = valid_arrays(sch, rng, CAMERA)
        if name in ("rl_control", "rl_control_reply"):  # the table as it travels while learning: the real shape
            arrays = {k: np.zeros((3, 3, 3, 3, 5), a.dtype) for k, a in arrays.items()}
        out[name] = {
            "fields": valid_fields(sch, rng),
            "arrays": {k: {"d": a.dtype.str, "s": list(a.shape), "b": a.tobytes()} for k, a in arrays.items()},
        }
    path.write_bytes(msgpack.packb(out, use_bin_type=True))


def _timed(fn: Any, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def worker(content_path: Path, n: int) -> None:
    """Time whichever codec `import deepnncar` finds (PYTHONPATH picks the tree); print JSON."""
    from deepnncar.messaging import codec

    content = msgpack.unpackb(content_path.read_bytes(), raw=False)
    typed = hasattr(codec, "build")  # this tree: the codec takes message objects
    if typed:
        from deepnncar.messages import SPECS
    result: dict[str, dict[str, float]] = {}
    for name, c in content.items():
        arrays = {k: np.frombuffer(a["b"], a["d"]).reshape(a["s"]) for k, a in c["arrays"].items()}
        fields = c["fields"]
        if typed:
            msg = codec.build(SPECS[name], fields, arrays)
            encode = lambda msg=msg: codec.encode(msg, CAMERA)  # noqa: E731
            frames = [bytes(f) for f in encode()]
            decode = lambda frames=frames, name=name: codec.decode(frames, name, CAMERA)  # noqa: E731
        else:
            encode = lambda name=name, fields=fields, arrays=arrays: codec.encode(name, fields, arrays)  # noqa: E731
            frames = [bytes(f) for f in encode()]
            decode = lambda frames=frames, name=name: codec.decode(frames, name)  # noqa: E731
        reps = max(50, n // (1 + sum(a.nbytes for a in arrays.values()) // 50_000))
        result[name] = {"encode_us": _timed(encode, reps), "decode_us": _timed(decode, reps)}
    print(json.dumps(result))


def run_worker(tree: Path, content: Path, n: int) -> dict[str, dict[str, float]]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run(
        [sys.executable, __file__, "--worker", str(content), "--n", str(n)],
        env=env,
        cwd=tree,
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


def fastest(runs: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    return {name: {k: min(r[name][k] for r in runs) for k in runs[0][name]} for name in runs[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ref", type=Path, help="source tree of the earlier codec")
    parser.add_argument("--n", type=int, default=5000, help="calls per measurement (fewer for big messages)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker is not None:
        worker(args.worker, args.n)
        return
    with tempfile.TemporaryDirectory() as tmp:
        content = Path(tmp) / "content.msgpack"
        make_content(content)
        ref_runs, new_runs = [], []
        for _ in range(args.rounds):
            if args.ref is not None:
                ref_runs.append(run_worker(args.ref, content, args.n))
            new_runs.append(run_worker(ROOT, content, args.n))
    after = fastest(new_runs)
    before = fastest(ref_runs) if ref_runs else None
    rows = {}
    print(f"{'message':>18} {'encode µs':>18} {'decode µs':>18}   (before -> after)")
    for name, a in after.items():
        b = before.get(name) if before else None
        rows[name] = {"after": a, "before": b}
        if b is None:
            print(f"{name:>18} {a['encode_us']:>18.1f} {a['decode_us']:>18.1f}")
        else:
            rows[name]["ratio"] = {k: a[k] / b[k] for k in a}
            enc, dec = f"{b['encode_us']:.1f} -> {a['encode_us']:.1f}", f"{b['decode_us']:.1f} -> {a['decode_us']:.1f}"
            print(f"{name:>18} {enc:>18} {dec:>18}")
    if args.out is not None:
        meta = {"command": "scripts/bench_codec.py " + " ".join(sys.argv[1:]), "n": args.n, "rounds": args.rounds}
        args.out.write_text(json.dumps({"meta": meta, "messages": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
