#!/usr/bin/env bash
# Study (not a test): wedge_entry_2d (issue 14, seed §5.3) at several resolutions and variants, each
# judged by tests/validation/wedge.py against Zhao, Faltinsen & Aarsnes (1996), with its cost.
#   tests/bench/wedge_study.sh [BUILD_DIR] [RANKS] [SPACINGS...]   (default: build, 1 rank, 0.01 0.005)
# 0.0025 m (720,000 fluid particles) is a third resolution: add it to SPACINGS (about 8 times the
# cost of 0.005 m). Variants at the first spacing: VARIANTS=1 (default) adds delta_sph = 0 (the
# force noise without δ-SPH) and the seed's 72.5 kg/m (wedge_entry_2d_seed.json).
# Runs to END (default 0.03 s). Work folder WEDGE_WORK (kept; finished runs are not redone).
# Writes tests/validation/results/wedge_study.json and prints a table (README "The falling wedge").
# Cost: core-seconds = step-loop wall time x ranks; the seed's Table 2: 170 us per particle-step
# (serial, 0.01 m); ratio = 170 / ours.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
ranks=${2:-1}
shift 2 || true
spacings=("$@")
[ ${#spacings[@]} -eq 0 ] && spacings=(0.01 0.005)
end=${END:-0.03}
work=${WEDGE_WORK:-$(mktemp -d)}
run() {  # out case sets...
  local out=$1 case=$2
  shift 2
  [ -f "$out/summary.json" ] && return 0
  if [ "$ranks" -gt 1 ]; then
    mpirun --allow-run-as-root --oversubscribe -np "$ranks" "$build/bin/sph-engine" run "$case" --out "$out" --quiet \
      --set time.end="$end" --set output.snapshot_interval=0 "$@" || echo "run $out failed"
  else
    "$build/bin/sph-engine" run "$case" --out "$out" --quiet --set time.end="$end" --set output.snapshot_interval=0 "$@" ||
      echo "run $out failed"
  fi
}
labels=()
for dx in "${spacings[@]}"; do
  run "$work/wedge_$dx" "$here/engine/cases/wedge_entry_2d.json" --set particle_spacing="$dx"
  labels+=("wedge_$dx")
done
if [ "${VARIANTS:-1}" = 1 ]; then
  dx=${spacings[0]}
  run "$work/wedge_nodelta_$dx" "$here/engine/cases/wedge_entry_2d.json" --set particle_spacing="$dx" --set physics.delta_sph=0
  run "$work/wedge_seed_$dx" "$here/engine/cases/wedge_entry_2d_seed.json" --set particle_spacing="$dx"
  labels+=("wedge_nodelta_$dx" "wedge_seed_$dx")
fi
/usr/bin/python3 - "$here" "$work" "${labels[@]}" <<'PY'
import json, os, sys
here, work, labels = sys.argv[1], sys.argv[2], sys.argv[3:]
sys.path.insert(0, os.path.join(here, "tests", "validation"))
import wedge
rows = []
for lab in labels:
    out = os.path.join(work, lab)
    if not os.path.isfile(os.path.join(out, "summary.json")):
        print("missing", out)
        continue
    m = wedge.metrics(out)
    s = json.load(open(os.path.join(out, "summary.json")))
    m["run"] = lab
    m["dx"] = s["resolved_case"]["particle_spacing"]
    # Core-seconds two ways: the ranks' thread CPU time in the SPH work (what a shared, loaded
    # machine does not inflate) and the step loop's wall time x ranks.
    m["core_s_cpu"] = sum(r["sph_cpu"] for r in s["per_rank"])
    m["cpu_us_per_particle_step"] = 1e6 * m["core_s_cpu"] / (s["n_fluid"] * s["steps"])
    m["core_s_wall"] = s["step_loop_time_s"] * s["ranks"]
    m["ratio_to_seed_170us"] = 170.0 / m["cpu_us_per_particle_step"]
    m["ratio_to_seed_170us_wall"] = 170.0 / s["core_us_per_particle_step"]
    m["targets_met"] = {"v20_within_0.1": abs(m["v20_err"]) <= 0.1, "peak_within_10pct": abs(m["peak_err"]) <= 0.1,
                        "peak_time_within_2ms": abs(m["peak_time_err"]) <= 0.002,
                        "drop_at_22.5ms": m["drop"] is not None and m["drop"] <= 0.65}
    rows.append(m)
hdr = "| run | fluid particles | v(20 ms) m/s (5.02) | peak N/m (25,750) | peak time ms (14.5) | F(22.5)/peak (0.45) | noise N/m (% of peak) | crossings (reverts) | core-s CPU (wall) | CPU us/particle-step (wall) | 170 us / ours, CPU (wall) |"
print(hdr)
print("|---" * (hdr.count("|") - 1) + "|")
for m in rows:
    print(f"| {m['run']} | {m['n_fluid']:,} | {m['v20']:.3f} ({m['v20_err']:+.3f}) | {m['peak']:,.0f} ({100 * m['peak_err']:+.1f} %) | "
          f"{1e3 * m['peak_time']:.1f} ({1e3 * m['peak_time_err']:+.1f}) | {m['drop']:.2f} | {m['noise']:,.0f} ({100 * m['noise_rel']:.1f} %) | "
          f"{m['solid_crossings']} ({m['solid_shift_reverts']}) | {m['core_s_cpu']:.0f} ({m['core_s_wall']:.0f}) | "
          f"{m['cpu_us_per_particle_step']:.2f} ({m['core_us_per_particle_step']:.2f}) | "
          f"{m['ratio_to_seed_170us']:.0f} ({m['ratio_to_seed_170us_wall']:.0f}) |")
res = os.path.join(here, "tests", "validation", "results", "wedge_study.json")
with open(res, "w") as fh:
    json.dump(rows, fh, indent=1)
print("wrote", res)
PY
