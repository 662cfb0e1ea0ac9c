#!/usr/bin/env bash
# One probed run: ./run_hops.sh TREE OUTDIR STRATEGY [DURATION]. TREE is a scratch copy of a commit (git archive, with
# deepnncar/actors and deepnncar/hal linked to ../actors and ../hal as the wheel lays them out), probed by probe.py.
# Needs DEEPNNCAR_CACHE and VENV (the python to use) in the environment.
set -euo pipefail
tree=$1 out=$2 strategy=$3 duration=${4:-20}
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$out" && mkdir -p "$out"
uptime > "$out/load.txt"
(cd "$tree" && DNC_HOPLOG="$out" PYTHONPATH="$tree" "$VENV" -m deepnncar.cli up --hal sim --quiet --strategy "$strategy" \
    --duration "$duration" --report "$out/report.json" --log "$out/up.log" > "$out/up.txt" 2>&1)
uptime >> "$out/load.txt"
"$VENV" "$here/hops.py" "$out" > "$out/hops.json"
