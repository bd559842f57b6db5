#!/bin/bash
# requests per hour of the proposal-label generator with each backend, interleaved shard by shard
cd "$(dirname "$0")/../.."
rm -rf ${OUT:-/tmp}/rate_compiled ${OUT:-/tmp}/rate_coal
for k in 1 2 3 4 5 6; do
  for b in compiled coal; do
    .venv/bin/python -m pls_planner.cli dataset proposals --out ${OUT:-/tmp}/rate_$b --requests 24 --shard-size 4 --seed 505 \
      --max-shards 1 --set proposals.min_rrt_s=0 --set proposals.min_rrt_checks=10000 --set proposals.ik_restarts=8 \
      --set proposals.reference_time_limit_s=0.5 --set collision.backend=$b > /dev/null 2>&1
  done
done
