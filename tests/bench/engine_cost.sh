#!/usr/bin/env bash
# Benchmark (not a test): core-us per particle-step and peak memory per particle on the seed's
# dam break at 0.01 m (20,000 fluid particles), 1 rank, 1 thread, over the first 0.5 s, no output.
#   tests/bench/engine_cost.sh [BUILD_DIR] [extra --set ...]
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
shift || true
out=$(mktemp -d)
/usr/bin/time -f "%M" -o "$out/rss_kib" "$build/bin/sph-engine" run "$here/engine/cases/dam_break_2d.json" \
  --out "$out" --quiet --set particle_spacing=0.01 --set time.end=0.5 --set output.snapshot_interval=0 --set output.gauge_interval=0.05 "$@"
/usr/bin/python3 - "$out" <<'PY'
import json, sys
d = sys.argv[1]
s = json.load(open(f"{d}/summary.json"))
rss = int(open(f"{d}/rss_kib").read().split()[-1])
n = s["n_fluid"]
print(f"dam_break_2d 1 rank: {n} fluid + {s['n_wall']} wall particles, {s['steps']} steps in {s['step_loop_time_s']:.1f} s")
print(f"  {s['core_us_per_particle_step']:.3f} core-us per particle-step")
print(f"  peak RSS {rss/1024:.1f} MiB = {rss*1024/n:.0f} bytes per fluid particle")
PY
rm -rf "$out"
