#!/usr/bin/env bash
# A/B of deepnncar bench: A = an older tree (main at da1c5c3 here), B = this checkout; alternating order.
# usage: ab.sh OUTDIR ROUNDS [bench args...]
set -u
out=$1; rounds=$2; shift 2
ARGS=("$@")
mkdir -p "$out"
# Side A is a source tree of the older commit: `git archive REV | tar -x -C DIR`, then `ln -s ../actors DIR/deepnncar/actors`
# and `ln -s ../hal DIR/deepnncar/hal` (the installed package maps deepnncar.actors to the checkout's actors/).
# A_TREE=DIR is required; PY (default: this checkout's .venv) and DEEPNNCAR_CACHE may be set.
here=$(cd "$(dirname "$0")" && git rev-parse --show-toplevel)
A_TREE=${A_TREE:?set A_TREE to the source tree of side A, see above}
PY=${PY:-$here/.venv/bin/python}
export DEEPNNCAR_CACHE=${DEEPNNCAR_CACHE:-$(mktemp -d)}
run() {  # side round
  local side=$1 r=$2 pp=$here
  [ "$side" = A ] && pp=$A_TREE
  echo "$side r$r start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
  (cd "$(mktemp -d)" && DEEPNNCAR_HOME=$pp PYTHONPATH=$pp $PY -m deepnncar.cli bench --out "$out/$side-r$r.json" "${ARGS[@]}" > "$out/$side-r$r.txt" 2>&1)
  local rc=$?
  echo "$side r$r end $(date -u +%T) rc=$rc load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
}
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then run A "$r"; run B "$r"; else run B "$r"; run A "$r"; fi
done
