#!/usr/bin/env bash
# One A/B pair of `deepnncar bench`, back to back: ./run_ab.sh ROUND FIRST SECOND [bench args...]; FIRST/SECOND are
# main or branch, each a scratch tree /tmp/foot5-{main,branch} (git archive, with deepnncar/actors and deepnncar/hal
# linked to ../actors and ../hal as the wheel lays them out) run with the worktree's venv. Needs DEEPNNCAR_CACHE.
set -euo pipefail
round=$1 first=$2 second=$3; shift 3
here=$(cd "$(dirname "$0")" && pwd)
venv=${VENV:-$here/../../.venv/bin/python}
for v in "$first" "$second"; do
    out="$here/bench-ab-$v-$round"
    { echo "start $(date -u +%H:%M:%S) $(uptime)"; } > "$out.load.txt"
    (cd "/tmp/foot5-$v" && PYTHONPATH="/tmp/foot5-$v" "$venv" -m deepnncar.cli bench --out "$out.json" "$@" > "$out.txt" 2>&1)
    { echo "end   $(date -u +%H:%M:%S) $(uptime)"; } >> "$out.load.txt"
done
