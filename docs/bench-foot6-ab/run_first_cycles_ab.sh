#!/usr/bin/env bash
# First-cycle skips/misses A/B, alternating: `deepnncar up --hal sim --strategy dw --speed 0.35 --cycles 150 --quiet`
# in tree A, then tree B, ROUNDS times (the reconnect fix's own A/B command, docs/bench-reconnect-ab/).
# usage: run_first_cycles_ab.sh TREE_A TREE_B OUTDIR ROUNDS; DEEPNNCAR_CACHE must be set.
set -euo pipefail
a=$1 b=$2 out=$3 rounds=$4
py=$(cd "$(dirname "$0")/../.." && pwd)/.venv/bin/python
mkdir -p "$out"; out=$(cd "$out" && pwd)
for i in $(seq 1 "$rounds"); do
  for side in A B; do
    tree=$a; [ "$side" = B ] && tree=$b
    load=$(cut -d' ' -f1 /proc/loadavg)
    (cd "$tree" && PYTHONPATH="$tree" "$py" -m deepnncar.cli up --hal sim --strategy dw --speed 0.35 --cycles 150 \
      --quiet --report "$out/up-$side-$i.json" > /dev/null 2>&1)
    echo "$side $i load $load"
  done
done
