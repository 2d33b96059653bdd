#!/bin/bash
# Every figure of BENCHMARKS.md, in order (~20 min on the 2-core machine; run it idle).
# Output: benchmarks/results/*.txt and *.json.  Not part of `make test`.
set -eu
cd "$(dirname "$0")/.."
export AMENT_PREFIX_PATH="$PWD/.venv" ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY
PY=.venv/bin/python
OUT=benchmarks/results
mkdir -p "$OUT"
uptime | tee "$OUT/uptime_start.txt"
.venv/bin/wmr-formation bench --repeat 5 --json "$OUT/offline.json" | tee "$OUT/offline.txt"
$PY benchmarks/transport_latency.py --duration 60 | tee "$OUT/transport.txt"
$PY benchmarks/transport_latency.py --pingpong --duration 10 | tee -a "$OUT/transport.txt"
$PY benchmarks/realtime_loop.py --followers 4 --duration 60 --json "$OUT/realtime_4.json" \
    | tee "$OUT/realtime_4.txt"
$PY benchmarks/realtime_loop.py --followers 4 --duration 60 --per-process 0 \
    --json "$OUT/realtime_4_team.json" | tee "$OUT/realtime_4_team.txt"
$PY benchmarks/lockstep_speed.py --followers 4 --duration 20 --repeat 3 \
    --json "$OUT/lockstep_4.json" | tee "$OUT/lockstep_4.txt"
$PY benchmarks/lockstep_speed.py --followers 8,16 --duration 10 --repeat 3 \
    --json "$OUT/lockstep_8_16.json" | tee "$OUT/lockstep_8_16.txt"
$PY benchmarks/realtime_loop.py --followers 8,12 --duration 60 \
    --json "$OUT/capacity_process.json" | tee "$OUT/capacity_process.txt"
$PY benchmarks/realtime_loop.py --followers 8,12,16,32 --duration 60 --per-process 0 \
    --json "$OUT/capacity_team.json" | tee "$OUT/capacity_team.txt"
$PY benchmarks/startup.py --repeat 5 | tee "$OUT/startup.txt"
$PY benchmarks/demo_time.py --repeat 3 --json "$OUT/demo_time.json" | tee "$OUT/demo_time.txt"
$PY benchmarks/node_rss.py --json "$OUT/node_rss.json" -- 1 --lockstep --duration 20 \
    --no-progress | tee "$OUT/node_rss.txt"
$PY benchmarks/node_rss.py --json "$OUT/node_rss_team.json" -- 1 --lockstep --duration 20 \
    --no-progress --followers-per-process 4 | tee "$OUT/node_rss_team.txt"
uptime | tee "$OUT/uptime_end.txt"
