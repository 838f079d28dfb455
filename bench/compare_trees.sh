#!/usr/bin/env bash
# The quick benchmarks of two checkouts in one sitting, alternated script by script, each
# tree's own scripts on its own code: bash bench/compare_trees.sh OLD_TREE NEW_TREE
# (BENCHMARKS.md, "The onboard-vehicle refactor"). PYTHON defaults to python3.
set -euo pipefail
old=$1; new=$2; py=${PYTHON:-python3}
for b in bench_autopilot.py bench_plant.py bench_comms.py bench_fleet.py bench_sitl.py; do
  for tree in "$old" "$new"; do
    echo "### $tree bench/$b (load $(cut -d' ' -f1 /proc/loadavg), $(date -u +%H:%M:%S))"
    (cd "$tree" && env -u PYTHONPATH "$py" "bench/$b" 2>&1)
    echo
  done
done
for i in 1 2 3; do
  for tree in "$old" "$new"; do
    echo "### $tree bench/bench_autopilot.py, repeat $i"
    (cd "$tree" && env -u PYTHONPATH "$py" bench/bench_autopilot.py 2>&1)
  done
done
