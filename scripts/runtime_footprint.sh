#!/bin/bash
# The runtime-only install's footprint (docs/install.md): builds VENV (default /tmp/rt-venv) from
# requirements/runtime.txt and this package (no torch), starts the node in PLS mode with the
# shipped model and its shipped parameter file, and prints the venv's size and the node's RSS
# once it says "ready". Usage: scripts/runtime_footprint.sh [VENV]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
VENV=${1:-/tmp/rt-venv}
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --upgrade pip
  "$VENV/bin/pip" install -q -r "$ROOT/requirements/runtime.txt"
fi
"$VENV/bin/pip" install -q --no-deps --force-reinstall "$ROOT" 2>/dev/null
if "$VENV/bin/python" -c "import torch" 2>/dev/null; then echo "torch is installed in $VENV: not a runtime-only venv" >&2; exit 1; fi
echo "venv: $(du -sh "$VENV" | cut -f1) ($VENV, $("$VENV/bin/pip" list 2>/dev/null | tail -n +3 | wc -l) packages)"
LOG=$(mktemp)
cd /tmp
ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((RANDOM % 100 + 100))} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
  "$VENV/bin/pls_planner" --ros-args --params-file "$VENV/share/pls_planner/config/pls_planner.yaml" > "$LOG" 2>&1 &
PID=$!
for _ in $(seq 1 240); do grep -q "ready\|FATAL" "$LOG" && break; sleep 0.5; done
sleep 1
grep -o "pls_planner ready: mode [A-Za-z ]*" "$LOG" || { cat "$LOG"; kill "$PID"; exit 1; }
echo "node RSS at start: $(awk '/VmRSS/ {printf "%.0f MB", $2 / 1024}' /proc/$PID/status)"
kill -INT "$PID"; wait "$PID" || true
rm -f "$LOG"
