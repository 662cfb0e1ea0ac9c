#!/usr/bin/env bash
# deepnncar bench A/B, alternating A and B ROUNDS times:
#   deepnncar bench --strategy dw --duration 10 --frames 100 --hops 200 --start zygote --out OUTDIR/bench-SIDE-I.json
# usage: run_bench_ab.sh TREE_A TREE_B OUTDIR ROUNDS; DEEPNNCAR_CACHE must be set.
set -euo pipefail
a=$1 b=$2 out=$3 rounds=$4
py=$(cd "$(dirname "$0")/../.." && pwd)/.venv/bin/python
mkdir -p "$out"; out=$(cd "$out" && pwd)
for i in $(seq 1 "$rounds"); do
  for side in A B; do
    tree=$a; [ "$side" = B ] && tree=$b
    uptime > "$out/bench-$side-$i.load.txt"
    (cd "$tree" && PYTHONPATH="$tree" "$py" -m deepnncar.cli bench --strategy dw --duration 10 --frames 100 \
      --hops 200 --start zygote --out "$out/bench-$side-$i.json" > "$out/bench-$side-$i.txt" 2>&1)
    uptime >> "$out/bench-$side-$i.load.txt"
    echo "$side $i $(grep -E '^dw ' "$out/bench-$side-$i.txt")"
  done
done
