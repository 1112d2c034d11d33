#!/usr/bin/env bash
# The main job: the seed paper's 2D dam break (engine/cases/dam_break_2d.json) on 2 MPI ranks, at
# 0.025 m (3,200 particles, about a minute here). The paper's full 0.01 m case is one --set away:
#   deploy/run-dam-break.sh --set particle_spacing=0.01
# Extra arguments are passed to sph-engine (e.g. --set time.end=1.0).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
out=${SPH_OUT:-$here/out/dam_break_2d}
ranks=${SPH_RANKS:-2}
mpirun_flags=(--oversubscribe)
[ "$(id -u)" -eq 0 ] && mpirun_flags+=(--allow-run-as-root)
mpirun "${mpirun_flags[@]}" -np "$ranks" "$here/build/bin/sph-engine" run "$here/engine/cases/dam_break_2d.json" \
  --out "$out" --set particle_spacing=0.025 "$@"
echo
echo "results in $out: summary.json, gauges.csv, telemetry.ndjson, particles_*.h5 (open particles.xdmf in ParaView)"
/usr/bin/python3 - "$out/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"status {s['status']}: {s['steps']} steps to t = {s['sim_time']:.3f} s in {s['wall_time_s']:.1f} s on "
      f"{s['ranks']} ranks, {s['n_fluid']} fluid particles, {s['core_us_per_particle_step']:.2f} core-us per particle-step")
PY
ref="$here/../shared/reference/dambreak_front_martin_moyce_n2-2_table2.csv"
if [ -f "$ref" ]; then /usr/bin/python3 "$here/deploy/compare_front.py" "$out" "$ref"; fi
