#!/usr/bin/env bash
# The first cycles: `deepnncar up --hal sim --strategy dw --speed 0.35 --cycles 150 --quiet`, side A (main, da1c5c3)
# and side C (this branch), alternating, N rounds; the report and the traced cycles (--record) of each run kept.
# usage: run.sh OUTDIR ROUNDS CDIR   (CDIR: the tree for side C, empty = the worktree)
set -u
out=$1; rounds=$2; cdir=${3:-}
mkdir -p "$out"
# Side A is a source tree of the older commit: `git archive REV | tar -x -C DIR`, then `ln -s ../actors DIR/deepnncar/actors`
# and `ln -s ../hal DIR/deepnncar/hal` (the installed package maps deepnncar.actors to the checkout's actors/).
# A_TREE=DIR is required; PY (default: this checkout's .venv) and DEEPNNCAR_CACHE may be set.
here=$(cd "$(dirname "$0")" && git rev-parse --show-toplevel)
A_TREE=${A_TREE:?set A_TREE to the source tree of side A, see above}
PY=${PY:-$here/.venv/bin/python}
export DEEPNNCAR_CACHE=${DEEPNNCAR_CACHE:-$(mktemp -d)}
run() {
  local side=$1 r=$2 pp=""
  [ "$side" = A ] && pp=$A_TREE
  [ "$side" = C ] && pp=$cdir
  echo "$side r$r start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
  (cd "$(mktemp -d)" && DEEPNNCAR_HOME=${pp:-$here} PYTHONPATH=$pp $PY -m deepnncar.cli up --hal sim --strategy dw --speed 0.35 --cycles 150 --quiet \
     --report "$out/$side-r$r.json" > "$out/$side-r$r.txt" 2>&1)
  echo "$side r$r end $(date -u +%T) rc=$? load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
}
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then run A "$r"; run C "$r"; else run C "$r"; run A "$r"; fi
done
