#!/usr/bin/env bash
# Benchmark (not a test): a 3D run of at least a million fluid particles on one rank, a few
# steps: the memory estimate (`sph-engine check`), then setup time, peak memory
# (/usr/bin/time -v) and time per step. Run it once, when the machine is least loaded.
#   tests/bench/big3d.sh [BUILD_DIR] [SPACING (default 0.0125 m: 1,024,000 fluid)] [STEPS (default 4)]
# The seed's 3D dam break (§5.5) geometry, dam_break_3d.json, refined; a fixed dt = 0.2 h / c0
# (c0 = 10 sqrt(g H), H = 1 m), so the run makes exactly STEPS steps; only the final snapshot
# (not timed: the step loop excludes it) and no gauges but the front.
# Setup time = the process's wall time before the run loop starts: process wall (MPI start, case
# read and check, the particles, lattice, neighbour lists and ghosts built) - the engine's
# wall_time_s (which starts after the solver is built); wall_time_s - step_loop_time_s is the
# final snapshot and the summary.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
dx=${2:-0.0125}
steps=${3:-4}
out=${OUT:-$(mktemp -d)}
mkdir -p "$out"
dt=$(/usr/bin/python3 -c "import math; print(f'{0.2 * 1.5 * $dx / (10 * math.sqrt(9.81)):.9g}')")
end=$(/usr/bin/python3 -c "print(f'{$dt * ($steps - 0.5):.9g}')")
sets=(--set particle_spacing="$dx" --set time.dt="$dt" --set time.end="$end" --set output.snapshot_interval=0
      --set output.gauge_interval=1 --set 'gauges=[{"name":"front","kind":"front"}]')
echo "big3d: dam_break_3d at $dx m, $steps steps of $dt s; load average $(cut -d' ' -f1-3 /proc/loadavg)"
"$build/bin/sph-engine" check "$here/engine/cases/dam_break_3d.json" "${sets[@]}" --ranks 1
t0=$(date +%s.%N)
/usr/bin/time -v -o "$out/time_v.txt" "$build/bin/sph-engine" run "$here/engine/cases/dam_break_3d.json" \
  --out "$out/run" --quiet "${sets[@]}"
t1=$(date +%s.%N)
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 - "$out" "$t0" "$t1" <<'PY'
import json, sys
out, t0, t1 = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
s = json.load(open(f"{out}/run/summary.json"))
tv = dict(l.strip().split(": ", 1) for l in open(f"{out}/time_v.txt") if ": " in l)
rss_kib = int(tv["Maximum resident set size (kbytes)"])
tel = [json.loads(l) for l in open(f"{out}/run/telemetry.ndjson")]
per_step = [t["ranks"][0]["sph_time"] + t["ranks"][0]["comm_time"] for t in tel]
cpu_step = [t["ranks"][0]["sph_cpu"] for t in tel]
wall = s["wall_time_s"]; loop = s["step_loop_time_s"]
n = s["n_fluid"]
print(f"fluid {n:,}, ghosts {s['n_wall']:,}, steps {s['steps']}, dt {tel[0]['dt']:.4g} s")
print(f"process wall {t1 - t0:.1f} s: setup {t1 - t0 - wall:.1f} s, step loop {loop:.1f} s, final snapshot + summary {wall - loop:.1f} s")
print(f"time per step {loop / s['steps']:.2f} s (steps: " + ", ".join(f"{x:.2f}" for x in per_step) + " s); "
      f"{s['core_us_per_particle_step']:.2f} core-us per particle-step")
print(f"CPU time per step {sum(cpu_step) / len(cpu_step):.2f} s (" + ", ".join(f"{x:.2f}" for x in cpu_step) + " s): "
      f"{sum(cpu_step) / len(cpu_step) / n * 1e6:.2f} CPU-us per particle-step (the load shares the core: wall > CPU)")
print(f"peak RSS {rss_kib / 1024:.0f} MiB (/usr/bin/time -v) = {rss_kib * 1024 / n:.0f} B per fluid particle; "
      f"engine's own peak_rss_mib {s['peak_rss_mib']:.0f}; user {tv['User time (seconds)']} s, sys {tv['System time (seconds)']} s")
json.dump({"n_fluid": n, "n_wall": s["n_wall"], "steps": s["steps"], "dt": tel[0]["dt"], "dx": s["resolved_case"]["particle_spacing"],
           "wall_time_s": wall, "setup_s": t1 - t0 - wall, "step_loop_time_s": loop, "process_wall_s": t1 - t0,
           "step_s": per_step, "step_cpu_s": cpu_step, "core_us_per_particle_step": s["core_us_per_particle_step"],
           "cpu_us_per_particle_step": sum(cpu_step) / len(cpu_step) / n * 1e6, "load_avg": open("/proc/loadavg").read().split()[:3],
           "peak_rss_kib": rss_kib}, open(f"{out}/big3d.json", "w"), indent=1)
print(f"record: {out}/big3d.json")
PY
