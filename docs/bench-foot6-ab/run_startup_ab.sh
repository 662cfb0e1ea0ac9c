#!/usr/bin/env bash
# Start-up A/B, alternating: scripts/bench_startup.py --repeat 1 in tree A, then in tree B, ROUNDS times.
# usage: run_startup_ab.sh TREE_A TREE_B OUTDIR ROUNDS [STRATEGY]
# Both trees run with this worktree's venv (PYTHONPATH=TREE, cwd TREE); DEEPNNCAR_CACHE must be set.
set -euo pipefail
a=$1 b=$2 out=$3 rounds=$4 strategy=${5:-dw}
py=$(cd "$(dirname "$0")/../.." && pwd)/.venv/bin/python
mkdir -p "$out"; out=$(cd "$out" && pwd)
for i in $(seq 1 "$rounds"); do
  for side in A B; do
    tree=$a; [ "$side" = B ] && tree=$b
    (cd "$tree" && PYTHONPATH="$tree" "$py" scripts/bench_startup.py --strategy "$strategy" --repeat 1 \
      --duration "${DURATION:-4}" --out "$out/startup-$side-$i.json" > "$out/startup-$side-$i.txt" 2>&1)
    echo "$side $i $(head -1 "$out/startup-$side-$i.txt")"
  done
done
