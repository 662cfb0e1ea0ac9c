#!/usr/bin/env bash
# Wake-ups per cycle: a sitecustomize (site/) counts each process's blocking zmq polls that really waited (nothing
# queued when called) and returned ready. A = main (da1c5c3), B = this branch; `up --strategy dw --cycles 600`.
# usage: run.sh OUTDIR ROUNDS
set -u
export DEEPNNCAR_CACHE=/tmp/dnc-cache-foot7 DEEPNNCAR_HOME=/work/wt/foot7
PY=/work/wt/foot7/.venv/bin/python
for r in $(seq 1 "$2"); do for side in A B; do
  pp=/tmp/foot7/wake/site; [ $side = A ] && pp=/tmp/foot7/A:/tmp/foot7/wake/site
  d=$1/$side-r$r; rm -rf "$d"; mkdir -p "$d"
  (cd /tmp && WAKE_OUT=$d PYTHONPATH=$pp $PY -m deepnncar.cli up --hal sim --strategy dw --speed 0.35 --cycles 600 \
     --quiet --report "$d/report.json" > "$d/up.txt" 2>&1)
done; done
