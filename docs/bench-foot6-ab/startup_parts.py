"""The start-up's parts this pass changed, timed in fresh interpreters of tree A and tree B, alternating (less noisy
on a shared machine than whole start-ups): `deepnncar up`'s parser (cli.build_parser, wall and user+sys CPU of the
whole interpreter), a cached track's load (load_track, 5 loads in one interpreter, the first and the median of the
rest) and the config's YAML (read_yaml of configs/default.yaml).

    DEEPNNCAR_CACHE=... python3 docs/bench-foot6-ab/startup_parts.py /tmp/foot6-A /tmp/foot6-B 8 > parts.json
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

PY = str(Path(__file__).resolve().parents[2] / ".venv" / "bin" / "python")
PARSER = (  # tree A's build_parser takes no command
    "from deepnncar import cli; import inspect; "
    "cli.build_parser(*(['up'] if 'command' in inspect.signature(cli.build_parser).parameters else []))"
)
TRACK = """
import json, time
from deepnncar.config import load_config, read_yaml, resolve_track
from deepnncar.paths import configs_dir
import deepnncar.sim.track as T
cfg = load_config(None, {"run.strategy": "dw"})
p = resolve_track(cfg.run.track)
ts = []
for _ in range(5):
    t = time.perf_counter(); T.load_track(p); ts.append(1000 * (time.perf_counter() - t))
ys = []
for _ in range(5):
    t = time.perf_counter(); read_yaml(configs_dir() / "default.yaml"); ys.append(1000 * (time.perf_counter() - t))
print(json.dumps({"track_ms": ts, "config_yaml_ms": ys}))
"""


def run(tree: str, code: str) -> tuple[float, float, str]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([PY, "-c", code], cwd=tree, env={**os.environ, "PYTHONPATH": tree}, capture_output=True,
                         text=True, check=True)  # fmt: skip
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, out.stdout


def main() -> int:
    trees = {"A": sys.argv[1], "B": sys.argv[2]}
    rounds = int(sys.argv[3])
    keys = ("parser_wall_s", "parser_cpu_s", "track_first_ms", "track_rest_ms", "config_yaml_ms")
    rows: dict[str, dict[str, list[float]]] = {s: {k: [] for k in keys} for s in trees}
    load = [os.getloadavg()[0]]
    for _ in range(rounds):
        for side, tree in trees.items():
            wall, cpu, _ = run(tree, PARSER)
            rows[side]["parser_wall_s"].append(round(wall, 3))
            rows[side]["parser_cpu_s"].append(round(cpu, 3))
            _, _, out = run(tree, TRACK)
            got = json.loads(out.strip().splitlines()[-1])
            rows[side]["track_first_ms"].append(round(got["track_ms"][0], 1))
            rows[side]["track_rest_ms"].append(round(statistics.median(got["track_ms"][1:]), 1))
            rows[side]["config_yaml_ms"].append(round(statistics.median(got["config_yaml_ms"][1:]), 1))
    load.append(os.getloadavg()[0])
    medians = {s: {k: statistics.median(v) for k, v in r.items()} for s, r in rows.items()}
    print(json.dumps({"trees": trees, "rounds": rounds, "load_1min_start_end": load, "median": medians, "runs": rows},
                     indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
