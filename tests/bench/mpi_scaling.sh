#!/usr/bin/env bash
# Benchmark (not a test): dam_break_2d at 0.01 m over the first 0.5 s on 1 and on 2 ranks, side by
# side: parallel efficiency T1 / (2 T2) and the communication share of the step time.
#   tests/bench/mpi_scaling.sh [BUILD_DIR] [extra --set ... for both runs]
# NP2_SETS adds settings to the 2-rank run only, e.g. a static split through the column:
#   NP2_SETS="--set decomposition.bounds.x=[1.2]" tests/bench/mpi_scaling.sh
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build}
shift || true
flags=(--oversubscribe)
[ "$(id -u)" -eq 0 ] && flags+=(--allow-run-as-root)
common=(run "$here/engine/cases/dam_break_2d.json" --quiet --set particle_spacing=0.01 --set time.end=0.5 --set output.snapshot_interval=0
        --set output.gauge_interval=0.05 "$@")
o1=$(mktemp -d) o2=$(mktemp -d)
"$build/bin/sph-engine" "${common[@]}" --out "$o1"
# shellcheck disable=SC2086
mpirun "${flags[@]}" -np 2 "$build/bin/sph-engine" "${common[@]}" ${NP2_SETS:-} --out "$o2"
/usr/bin/python3 - "$o1" "$o2" <<'PY'
import json, sys
s1, s2 = (json.load(open(f"{d}/summary.json")) for d in sys.argv[1:3])
t1, t2 = s1["step_loop_time_s"], s2["step_loop_time_s"]
comm = sum(r["comm_time"] for r in s2["per_rank"]) / sum(r["comm_time"] + r["sph_time"] for r in s2["per_rank"])
print(f"1 rank {t1:.1f} s, 2 ranks {t2:.1f} s: parallel efficiency T1/(2 T2) = {t1/(2*t2):.2f}")
print(f"communication share of step time on 2 ranks: {comm:.1%}")
for r in s2["per_rank"]:
    print(f"  rank {r['rank']}: sph {r['sph_time']:.1f} s, comm {r['comm_time']:.1f} s, {r['n_fluid']} fluid particles at the end")
PY
rm -rf "$o1" "$o2"
