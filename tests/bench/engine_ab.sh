#!/usr/bin/env bash
# Benchmark (not a test): two engine binaries A and B side by side, REPEATS interleaved runs each
# (A B A B ...), 1 rank, 1 thread, no snapshots. Prints per run and as medians: the wall
# core-us per particle-step (summary core_us_per_particle_step) and the thread-CPU us per
# particle-step (per_rank.sph_cpu, which a loaded machine disturbs less), the ratio B/A of the
# medians, the neighbour-list builds, and the load average before and after. RANKS=N (default 1)
# runs each under mpirun on N ranks, and adds the step loop's wall time (its medians and ratio).
#   tests/bench/engine_ab.sh ENGINE_A ENGINE_B CASE.json DX T_END [REPEATS=3] [extra --set ...]
set -euo pipefail
a=$1 b=$2 case_file=$3 dx=$4 t_end=$5 repeats=${6:-3}
shift 6 || shift $#
out=$(mktemp -d)
launch=()
[ "${RANKS:-1}" -gt 1 ] && launch=(mpirun --allow-run-as-root -np "$RANKS")
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq 1 "$repeats"); do
  for e in A B; do
    bin=$a; [ $e = B ] && bin=$b
    OMP_NUM_THREADS=1 "${launch[@]}" "$bin" run "$case_file" --out "$out/${e}$r" --quiet --set particle_spacing="$dx" \
      --set time.end="$t_end" --set output.snapshot_interval=0 "$@"
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 - "$out" "$repeats" <<'PY'
import json, statistics, sys
d, reps = sys.argv[1], int(sys.argv[2])
res = {"A": ([], [], []), "B": ([], [], [])}
for r in range(1, reps + 1):
    for e in "AB":
        s = json.load(open(f"{d}/{e}{r}/summary.json"))
        cpu = sum(r["sph_cpu"] for r in s["per_rank"]) * 1e6 / (s["steps"] * s["n_fluid"])
        res[e][0].append(s["core_us_per_particle_step"]); res[e][1].append(cpu); res[e][2].append(s["step_loop_time_s"])
        print(f"{e}{r}: {s['n_fluid']} fluid, {s['steps']} steps, builds {s.get('neighbour_list_builds', s['steps'])}, "
              f"{s['core_us_per_particle_step']:.3f} core-us/p-step (wall), {cpu:.3f} CPU-us/p-step, peak {s['peak_rss_mib']:.1f} MiB, "
              f"step loop {s['step_loop_time_s']:.3f} s")
for k, name in ((0, "wall core-us/particle-step"), (1, "CPU-us/particle-step"), (2, "step loop s")):
    ma, mb = statistics.median(res["A"][k]), statistics.median(res["B"][k])
    print(f"median {name}: A {ma:.3f}, B {mb:.3f}, B/A {mb/ma:.3f}")
PY
rm -rf "$out"
