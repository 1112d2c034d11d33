#!/usr/bin/env bash
# Study (not a test): the focused wave group without the plate (crest and time at the focus against linear
# superposition) and with it (elevation in front of the plate, the plate's horizontal load plate_fx).
#   tests/bench/flume_focused.sh [BUILD_DIR] [RANKS] [SPACING]      (default: build, 1 rank, the cases' spacing)
# Writes tests/validation/results/waves_focused.json and prints the figures (README "Focused wave group").
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
ranks=${2:-1}
dx=${3:-}
work=${FOCUSED_WORK:-$(mktemp -d)}
sets=(--set output.snapshot_interval=0)
[ -n "$dx" ] && sets+=(--set particle_spacing="$dx")
for c in focused_wave_2d_noplate focused_wave_2d; do
  out="$work/$c"
  if [ ! -f "$out/summary.json" ]; then
    if [ "$ranks" -gt 1 ]; then
      mpirun --allow-run-as-root --oversubscribe -np "$ranks" "$build/bin/sph-engine" run "$here/engine/cases/$c.json" \
        --out "$out" --quiet "${sets[@]}" || echo "$c failed"
    else
      "$build/bin/sph-engine" run "$here/engine/cases/$c.json" --out "$out" --quiet "${sets[@]}" || echo "$c failed"
    fi
  fi
done
/usr/bin/python3 - "$here" "$work" <<'PY'
import json, os, sys
here, work = sys.argv[1], sys.argv[2]
sys.path.insert(0, os.path.join(here, "tests", "validation"))
import waves
res = {}
for c, gauges in (("focused_wave_2d_noplate", ("eta_focus", "eta_26885", "eta_24")), ("focused_wave_2d", ("eta_26885", "eta_24"))):
    out = os.path.join(work, c)
    if not os.path.exists(os.path.join(out, "gauges.csv")):
        print(c, "no run")
        continue
    res[c] = {}
    for g in gauges:
        r = waves.focused_report(out, gauge=g)
        res[c][g] = r
        print(f"{c} {g} (x = {r['x']:.3f} m from the paddle): crest {r['crest']:.4f} m at {r['crest_time']:.3f} s; "
              f"linear {r['linear_crest']:.4f} m at {r['linear_time']:.3f} s: ratio {r['crest_ratio']:.3f}, "
              f"time {r['time_err']:+.3f} s; trough {r['trough']:.4f} m")
    for k, v in res[c][gauges[0]].items():
        if "_fx_" in k:
            print(f"   {k} = {v:.1f} N/m")
    s = os.path.join(out, "summary.json")
    if os.path.exists(s):
        res[c]["summary"] = {k: json.load(open(s)).get(k) for k in ("n_fluid", "steps", "wall_time_s", "ranks",
                                                                    "core_us_per_particle_step", "lost_particles")}
        print("  ", res[c]["summary"])
path = os.path.join(here, "tests", "validation", "results", "waves_focused.json")
json.dump(res, open(path, "w"), indent=1)
print("wrote", path)
PY
