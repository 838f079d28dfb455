#!/usr/bin/env bash
# Every benchmark of BENCHMARKS.md, one after the other, in one sitting (run from the
# repository root on a quiet machine): bash bench/run_all.sh | tee bench-results.md
set -euo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-python3}
echo "# $(date -u '+%Y-%m-%d %H:%M:%S UTC'), $(nproc) cores, $($py -V 2>&1)"
for cmd in "bench/bench_autopilot.py" "bench/bench_plant.py" "bench/bench_sitl.py" \
           "bench/bench_comms.py" "bench/bench_fleet.py" "bench/bench_fleet_sitl.py"; do
    echo
    echo "### \`python $cmd\` (load 1 min $(cut -d' ' -f1 /proc/loadavg), $(date -u +%H:%M:%S))"
    $py $cmd
done
echo
echo "# done $(date -u '+%H:%M:%S UTC')"
