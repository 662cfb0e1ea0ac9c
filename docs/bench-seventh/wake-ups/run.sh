#!/usr/bin/env bash
# Wake-ups per cycle: a sitecustomize (site/) counts each process's blocking zmq polls that really waited (nothing
# queued when called) and returned ready. A = main (da1c5c3), B = this branch; `up --strategy dw --cycles 600`.
# usage: run.sh OUTDIR ROUNDS
set -u
# Side A is a source tree of the older commit: `git archive REV | tar -x -C DIR`, then `ln -s ../actors DIR/deepnncar/actors`
# and `ln -s ../hal DIR/deepnncar/hal` (the installed package maps deepnncar.actors to the checkout's actors/).
# A_TREE=DIR is required; PY (default: this checkout's .venv) and DEEPNNCAR_CACHE may be set.
here=$(cd "$(dirname "$0")" && git rev-parse --show-toplevel)
A_TREE=${A_TREE:?set A_TREE to the source tree of side A, see above}
PY=${PY:-$here/.venv/bin/python}
export DEEPNNCAR_CACHE=${DEEPNNCAR_CACHE:-$(mktemp -d)}
site=$(cd "$(dirname "$0")" && pwd)/site
for r in $(seq 1 "$2"); do for side in A B; do
  home=$here; pp=$site; [ $side = A ] && home=$A_TREE && pp=$A_TREE:$site
  d=$1/$side-r$r; rm -rf "$d"; mkdir -p "$d"
  (cd "$(mktemp -d)" && WAKE_OUT=$d DEEPNNCAR_HOME=$home PYTHONPATH=$pp $PY -m deepnncar.cli up --hal sim --strategy dw --speed 0.35 --cycles 600 \
     --quiet --report "$d/report.json" > "$d/up.txt" 2>&1)
done; done
