#!/usr/bin/env bash
# Benchmark (not a test): the halo refresh behind interior work (issue 15). Two engine binaries,
# OLD (blocking refreshes) and NEW, on the seed's 2D dam break at 0.01 m (20,000 fluid
# particles; subdomains of equal particle counts from the start, as scaling.sh: the default halves
# would leave rank 1 without fluid), REPEATS interleaved rounds (A B A B ...) on 2 ranks, then the same on 1 rank for the
# parallel efficiency T1 / (2 T2) of each binary; no snapshots. Prints per run and as medians:
# the step-loop wall time, each rank's comm wait (summary per_rank comm_time, and the telemetry's
# per-step comm_time summed) and its refresh phases (comm_phases refresh_state and
# refresh_gradient), and whether each 2-rank pair's gauges are byte-identical (they must be).
# The load average is printed before and after: on a shared machine wall times are noisy.
#   tests/bench/overlap.sh OLD_ENGINE NEW_ENGINE [REPEATS=3] [extra --set ...]
#   env: DX (0.01), T_END (0.05), CASE (engine/cases/dam_break_2d.json), SKIP_NP1=1
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
old=$1 new=$2 repeats=${3:-3}
shift 3 || shift $#
case_file=${CASE:-$here/engine/cases/dam_break_2d.json}
sets=(--set particle_spacing=${DX:-0.01} --set time.end=${T_END:-0.05} --set output.snapshot_interval=0
      --set output.gauge_interval=0.01 --set load_balance.measure=particles --set load_balance.initial=true)
out=$(mktemp -d)
mpi=(mpirun --allow-run-as-root --oversubscribe --bind-to none -np)
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
nps="2"; [ "${SKIP_NP1:-0}" = 1 ] || nps="2 1"
for np in $nps; do
  for r in $(seq 1 "$repeats"); do
    for e in A B; do
      bin=$old; [ $e = B ] && bin=$new
      OMP_NUM_THREADS=1 "${mpi[@]}" "$np" "$bin" run "$case_file" --out "$out/np${np}_$e$r" --quiet "${sets[@]}" "$@"
    done
    if [ "$np" = 2 ]; then
      cmp -s "$out/np2_A$r/gauges.csv" "$out/np2_B$r/gauges.csv" && echo "round $r: gauges identical" ||
        echo "round $r: GAUGES DIFFER"
    fi
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 - "$out" "$repeats" "$nps" <<'PY'
import json, os, statistics, sys
d, reps, nps = sys.argv[1], int(sys.argv[2]), sys.argv[3].split()
def telemetry_comm(path, nranks):
    tot = [0.0] * nranks
    with open(path) as f:
        for line in f:
            for rk in json.loads(line)["ranks"]:
                tot[rk["rank"]] += rk["comm_time"]
    return tot
med = {}
for np in nps:
    for e in "AB":
        loop, comm, state, grad = [], [], [], []
        for r in range(1, reps + 1):
            run = f"{d}/np{np}_{e}{r}"
            s = json.load(open(f"{run}/summary.json"))
            pr = s["per_rank"]
            c = max(p["comm_time"] for p in pr)
            st = max(p["comm_phases"]["refresh_state"] for p in pr)
            gr = max(p["comm_phases"]["refresh_gradient"] for p in pr)
            tel = telemetry_comm(f"{run}/telemetry.ndjson", len(pr)) if os.path.exists(f"{run}/telemetry.ndjson") else []
            loop.append(s["step_loop_time_s"]); comm.append(c); state.append(st); grad.append(gr)
            print(f"np{np} {e}{r}: {s['steps']} steps, loop {s['step_loop_time_s']:.2f} s, comm max over ranks {c:.3f} s "
                  f"(telemetry per rank {', '.join(f'{x:.3f}' for x in tel)}), refresh_state {st:.3f} s, "
                  f"refresh_gradient {gr:.3f} s, phases rank 0 {json.dumps(pr[0]['comm_phases'])}")
        med[(np, e)] = [statistics.median(v) for v in (loop, comm, state, grad)]
        m = med[(np, e)]
        print(f"median np{np} {e}: loop {m[0]:.2f} s, comm {m[1]:.3f} s, refresh_state {m[2]:.3f} s, refresh_gradient {m[3]:.3f} s")
a, b = med[("2", "A")], med[("2", "B")]
print(f"2 ranks, NEW/OLD: loop {b[0]/a[0]:.3f}, comm {b[1]/a[1]:.3f}, refresh waits {(b[2]+b[3])/(a[2]+a[3]):.3f}")
if "1" in nps:
    for e in "AB":
        print(f"parallel efficiency {e}: T1/(2 T2) = {med[('1', e)][0] / (2 * med[('2', e)][0]):.3f}")
PY
rm -rf "$out"
