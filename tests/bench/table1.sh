#!/usr/bin/env bash
# Benchmark (not a test): the seed paper's Table 1 on this machine. dam_break_2d on 12 ranks
# (6 x 2), tests (a)-(d) of §5.1 plus the static decomposition, e_d = 0, a check every step;
# cpu_time stands in for running time (12 ranks share 2 cores here). Writes table1.json, the
# Fig. 12 heat map, the Fig. 8 particle counts and the Fig. 7 layouts as PNG into OUT.
#   tests/bench/table1.sh [OUT] [extra --set ...]     (default OUT: build/table1)
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
out=${1:-$here/build/table1}
shift || true
mkdir -p "$out"
flags=(--oversubscribe)
[ "$(id -u)" -eq 0 ] && flags+=(--allow-run-as-root)
common=(run "$here/engine/cases/dam_break_2d.json" --quiet --set decomposition.grid=[6,2]
        --set load_balance.tolerance=0 --set load_balance.interval=1 --set output.snapshot_interval=0
        --set output.gauge_interval=0.05 "$@")
run() {  # name measure initial
  echo "test $1: measure $2, initial balance $3"
  /usr/bin/time -f "%e" -o "$out/$1.wall" mpirun "${flags[@]}" -np 12 "$here/build/bin/sph-engine" "${common[@]}" \
    --set load_balance.measure="$2" --set load_balance.initial="$3" --out "$out/$1"
}
run static none false
run a particles false
run b particles true
run c cpu_time false
run d cpu_time true
/usr/bin/python3 "$here/tests/bench/table1_report.py" "$out"
