#!/usr/bin/env bash
# Benchmark (not a test): 1 rank x 1 thread against 1 rank x N threads on the seed's dam break at
# 0.01 m (20,000 fluid particles), REPEATS interleaved pairs, no snapshots. Prints each run's
# step-loop wall time and core-us per particle-step, the medians, the parallel efficiency
# T1 / (N T_N) of the medians, the load average before and after, and whether the two runs' gauges
# are byte-identical (they must be). The engine runs without mpirun (a singleton), so no binding
# puts the threads on one core.
#   tests/bench/threads_efficiency.sh [BUILD_DIR] [N=2] [REPEATS=3] [extra --set ...]
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
threads=${2:-2}
repeats=${3:-3}
shift 3 || shift $#
case_file=${CASE:-$here/engine/cases/dam_break_2d.json}
sets=(--set particle_spacing=${DX:-0.01} --set time.end=${T_END:-0.05} --set output.snapshot_interval=0 --set output.gauge_interval=0.01)
out=$(mktemp -d)
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq 1 "$repeats"); do
  for n in 1 "$threads"; do
    OMP_NUM_THREADS=1 "$build/bin/sph-engine" run "$case_file" --out "$out/r${r}_t$n" --quiet --threads "$n" "${sets[@]}" "$@"
  done
  cmp -s "$out/r${r}_t1/gauges.csv" "$out/r${r}_t$threads/gauges.csv" && echo "pair $r: gauges identical" || echo "pair $r: GAUGES DIFFER"
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 - "$out" "$threads" "$repeats" <<'PY'
import json, statistics, sys
d, n, reps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
t = {1: [], n: []}
for r in range(1, reps + 1):
    for k in (1, n):
        s = json.load(open(f"{d}/r{r}_t{k}/summary.json"))
        t[k].append(s["step_loop_time_s"])
        print(f"run {r} threads {k}: {s['steps']} steps, loop {s['step_loop_time_s']:.2f} s, "
              f"{s['core_us_per_particle_step']:.3f} core-us/particle-step, sph_cpu {s['per_rank'][0]['sph_cpu']:.2f} s")
m1, mn = statistics.median(t[1]), statistics.median(t[n])
print(f"median loop time: 1 thread {m1:.2f} s, {n} threads {mn:.2f} s; speed-up {m1/mn:.3f}, efficiency {m1/(n*mn):.3f}")
PY
rm -rf "$out"
