#!/usr/bin/env bash
# The first cycles: `deepnncar up --hal sim --strategy dw --speed 0.35 --cycles 150 --quiet`, side A (main, da1c5c3)
# and side C (this branch), alternating, N rounds; the report and the traced cycles (--record) of each run kept.
# usage: run.sh OUTDIR ROUNDS CDIR   (CDIR: the tree for side C, empty = the worktree)
set -u
out=$1; rounds=$2; cdir=${3:-}
mkdir -p "$out"
export DEEPNNCAR_CACHE=/tmp/dnc-cache-foot7 DEEPNNCAR_HOME=/work/wt/foot7
PY=/work/wt/foot7/.venv/bin/python
run() {
  local side=$1 r=$2 pp=""
  [ "$side" = A ] && pp=/tmp/foot7/A
  [ "$side" = C ] && pp=$cdir
  echo "$side r$r start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
  (cd /tmp && PYTHONPATH=$pp $PY -m deepnncar.cli up --hal sim --strategy dw --speed 0.35 --cycles 150 --quiet \
     --report "$out/$side-r$r.json" > "$out/$side-r$r.txt" 2>&1)
  echo "$side r$r end $(date -u +%T) rc=$? load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
}
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then run A "$r"; run C "$r"; else run C "$r"; run A "$r"; fi
done
