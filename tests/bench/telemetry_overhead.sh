#!/usr/bin/env bash
# Benchmark (not a test): what the per-step telemetry costs. The dam break on 2 ranks (a fixed
# split at x = 1, so that every run does the same work) with telemetry.interval = 1 (a record every step) and with telemetry
# effectively off (one record per 10^9 steps), alternated REPEAT times (default 7) so that both
# see the same machine; prints the median step-loop times, their ratio, and the engine's own
# timing of its telemetry work (summary.json telemetry.share_of_step_time).
#   tests/bench/telemetry_overhead.sh [BUILD_DIR] [extra --set ...]
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
shift || true
np=2 repeat=${REPEAT:-7}
out=$(mktemp -d)
sets=(--quiet --set particle_spacing=0.02 --set time.end=0.3 --set output.snapshot_interval=0
      --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0] "$@")
for i in $(seq "$repeat"); do
  for iv in 1 1000000000; do
    mpirun --allow-run-as-root --oversubscribe -np "$np" "$build/bin/sph-engine" run \
      "$here/engine/cases/dam_break_2d.json" --out "$out/iv${iv}_$i" "${sets[@]}" --set telemetry.interval=$iv
  done
done
/usr/bin/python3 - "$out" "$repeat" <<'PY'
import json, statistics, sys
d, n = sys.argv[1], int(sys.argv[2])
def runs(iv):
    return [json.load(open(f"{d}/iv{iv}_{i}/summary.json")) for i in range(1, n + 1)]
on, off = runs(1), runs(1000000000)
t_on = statistics.median(s["step_loop_time_s"] for s in on)
t_off = statistics.median(s["step_loop_time_s"] for s in off)
pair = statistics.median(a["step_loop_time_s"] / b["step_loop_time_s"] for a, b in zip(on, off))
share = statistics.median(s["telemetry"]["share_of_step_time"] for s in on)
print(f"telemetry every step: median step loop {t_on:.2f} s; telemetry off: {t_off:.2f} s; median pair ratio {pair:.4f}")
print(f"  the engine's own timing of its telemetry work: {100 * share:.3f} % of step time "
      f"({on[0]['telemetry']['records']} records, {on[0]['ranks']} ranks)")
PY
rm -rf "$out"
