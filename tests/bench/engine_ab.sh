#!/usr/bin/env bash
# Benchmark (not a test): two engine binaries A and B side by side, REPEATS interleaved runs each
# (A B A B ...), 1 rank, 1 thread, no snapshots. Prints per run and as medians: the wall
# core-us per particle-step (summary core_us_per_particle_step) and the thread-CPU us per
# particle-step (per_rank.sph_cpu, which a loaded machine disturbs less), the ratio B/A of the
# medians, the neighbour-list builds, and the load average before and after.
#   tests/bench/engine_ab.sh ENGINE_A ENGINE_B CASE.json DX T_END [REPEATS=3] [extra --set ...]
set -euo pipefail
a=$1 b=$2 case_file=$3 dx=$4 t_end=$5 repeats=${6:-3}
shift 6 || shift $#
out=$(mktemp -d)
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for r in $(seq 1 "$repeats"); do
  for e in A B; do
    bin=$a; [ $e = B ] && bin=$b
    OMP_NUM_THREADS=1 "$bin" run "$case_file" --out "$out/${e}$r" --quiet --set particle_spacing="$dx" \
      --set time.end="$t_end" --set output.snapshot_interval=0 "$@"
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 - "$out" "$repeats" <<'PY'
import json, statistics, sys
d, reps = sys.argv[1], int(sys.argv[2])
res = {"A": ([], []), "B": ([], [])}
for r in range(1, reps + 1):
    for e in "AB":
        s = json.load(open(f"{d}/{e}{r}/summary.json"))
        cpu = s["per_rank"][0]["sph_cpu"] * 1e6 / (s["steps"] * s["n_fluid"])
        res[e][0].append(s["core_us_per_particle_step"]); res[e][1].append(cpu)
        print(f"{e}{r}: {s['n_fluid']} fluid, {s['steps']} steps, builds {s.get('neighbour_list_builds', s['steps'])}, "
              f"{s['core_us_per_particle_step']:.3f} core-us/p-step (wall), {cpu:.3f} CPU-us/p-step, peak {s['peak_rss_mib']:.1f} MiB")
for k, name in ((0, "wall core-us"), (1, "CPU-us")):
    ma, mb = statistics.median(res["A"][k]), statistics.median(res["B"][k])
    print(f"median {name}/particle-step: A {ma:.3f}, B {mb:.3f}, B/A {mb/ma:.3f}")
PY
rm -rf "$out"
