#!/bin/bash
# run_threads.sh TAG [STRATEGY [up options...]]: one 32 s `deepnncar up` on the simulated HAL, per-thread CPU of every
# actor sampled from 8 s to 28 s by threads.py; results in ${OUT_BASE:-/tmp}/TAG. Run from the repository's root.
HERE="$(cd "$(dirname "$0")" && pwd)"
TAG=$1; STRAT=${2:-dw}; shift 2
OUT=${OUT_BASE:-/tmp}/$TAG; mkdir -p "$OUT"
uptime > "$OUT/uptime.txt"
.venv/bin/deepnncar up --hal sim --strategy "$STRAT" --speed 0.35 --duration 32 --quiet --report "$OUT/report.json" "$@" > "$OUT/up.log" 2>&1 &
UP=$!
sleep 8
python3 "$HERE/threads.py" 20 > "$OUT/threads.txt"
wait $UP
uptime >> "$OUT/uptime.txt"
cat "$OUT/uptime.txt" "$OUT/threads.txt"
