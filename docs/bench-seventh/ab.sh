#!/usr/bin/env bash
# A/B of deepnncar bench: A = main (da1c5c3, git archive in /tmp/foot7/A), B = the foot7 worktree; alternating order.
# usage: ab.sh OUTDIR ROUNDS [bench args...]
set -u
out=$1; rounds=$2; shift 2
ARGS=("$@")
mkdir -p "$out"
export DEEPNNCAR_CACHE=/tmp/dnc-cache-foot7 DEEPNNCAR_HOME=/work/wt/foot7
PY=/work/wt/foot7/.venv/bin/python
run() {  # side round
  local side=$1 r=$2 pp=""
  [ "$side" = A ] && pp=/tmp/foot7/A
  echo "$side r$r start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
  (cd /tmp && PYTHONPATH=$pp $PY -m deepnncar.cli bench --out "$out/$side-r$r.json" "${ARGS[@]}" > "$out/$side-r$r.txt" 2>&1)
  local rc=$?
  echo "$side r$r end $(date -u +%T) rc=$rc load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
}
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then run A "$r"; run B "$r"; else run B "$r"; run A "$r"; fi
done
