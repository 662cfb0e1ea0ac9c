#!/usr/bin/env bash
# camera kill -9 A/B, alternating A and B ROUNDS times, KILLS kills a run (camera_rejoin.py beside this file).
# usage: run_rejoin_ab.sh TREE_A TREE_B OUTDIR ROUNDS KILLS; run from the worktree (the harness is this tree's)
set -euo pipefail
a=$1 b=$2 out=$3 rounds=$4 kills=$5
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
for i in $(seq 1 "$rounds"); do
  for side in A B; do
    tree=$a; [ "$side" = B ] && tree=$b
    PYTHONPATH=. .venv/bin/python "$here/camera_rejoin.py" --tree "$tree" --actor camera --kills "$kills" \
      --out "$out/camera-$side-$i.json" > "$out/camera-$side-$i.txt" 2>&1
    echo "$side $i done"
  done
done
