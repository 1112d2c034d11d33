#!/usr/bin/env bash
# Benchmark (not a test): the seed's weak and strong scaling tests (Zhu et al. 2023, §5.4,
# eqs. (17)-(19), Figs. 21-22) on any rank count, on the 2D Stokes flume
# (engine/cases/stokes_flume_2d.json: piston paddle, sponge) or a still-water tank of the same
# shape, resized through the engine's --set overrides, a fixed number of steps each.
#
#   tests/bench/scaling.sh [options]
#     --build DIR        build folder with bin/sph-engine (default: ./build)
#     --out DIR          results folder (default: BUILD/scaling); runs in OUT/runs, table in
#                        OUT/scaling.json (one record per run, read by tests/bench/perf_model.py)
#     --mode weak|strong|both                                    (default both)
#     --per-rank LIST    weak scaling: fluid particles per rank  (default 3000,10000;
#                        the seed: 30000,100000,200000)
#     --total LIST       strong scaling: fluid particles in all  (default 24000;
#                        the seed: 2400000,15000000,38400000)
#     --ranks LIST       rank counts                             (default 1,2; the seed:
#                        60,120,240,480,960,1920). The first is the reference N_r of eqs. 17-19.
#     --steps N          steps per run                           (default 100; the seed: 1000)
#     --dx M             weak scaling's particle spacing (m)     (default 0.01; the seed's
#                        flume spacing is 0.004 m)
#     --case flume|still                                         (default flume)
#     --hostfile FILE    mpirun --hostfile FILE --map-by core --bind-to core
#     --repeat K         runs of each point, interleaved (the median is reported; default 1)
#     --dry-run          print the commands only
#   Seed sizes: --per-rank 30000,100000,200000 --total 2400000,15000000,38400000
#               --ranks 60,120,240,480,960,1920 --steps 1000 --dx 0.004
#
# Launch: inside a Slurm allocation (SLURM_NTASKS set) the ranks are started by
# `mpirun -np R` (Open MPI takes the nodes from the allocation, deploy/cluster.md), or by
# `srun --mpi=pmix -n R` with LAUNCHER=srun; rank counts above SLURM_NTASKS are skipped. With
# --hostfile, mpirun places them by the file. Otherwise they run here, oversubscribed when there
# are more ranks than cores: then only the critical path (Σ over steps of the slowest rank's SPH
# CPU time, summary.json load_balance.critical_path_s) means anything, not the wall time.
#
# Geometry. Weak: spacing dx fixed, still-water depth d = 0.7 m, the flume's length grows with
# the ranks, L = R n dx^2 / d, decomposed [R, 1] (at the seed's dx = 0.004 m and 30T a subdomain
# is 0.69 m x 0.7 m, square). Strong: the flume's own 19.65 m x 0.7 m of water, the spacing
# dx = sqrt(19.65 * 0.7 / N), decomposition "auto" (the most nearly square subdomains).
# Both: load_balance.measure = particles with the initial balance (subdomains of equal particle
# counts before the first step, then no checks), a fixed dt = 0.2 h / c0 so each run makes
# exactly --steps steps, no snapshots but the final one, no gauges.
# Efficiencies (per step, T = the slowest rank's step-loop wall time / steps; CP = the same with
# the critical path): weak e_w = T_r / T_i (eq. 17 as the seed uses it, reference the first rank
# count), strong S_s = N_r T_r / T_s and e_s = N_r T_r / (N_s T_s) (eqs. 18-19).
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=$here/build
out=
mode=both
per_rank=3000,10000
total=24000
ranks=1,2
steps=100
dx_weak=0.01
case_kind=flume
hostfile=
repeat=1
dry=0
while [ $# -gt 0 ]; do
  case "$1" in
    --build) build=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --mode) mode=$2; shift 2 ;;
    --per-rank) per_rank=$2; shift 2 ;;
    --total) total=$2; shift 2 ;;
    --ranks) ranks=$2; shift 2 ;;
    --steps) steps=$2; shift 2 ;;
    --dx) dx_weak=$2; shift 2 ;;
    --case) case_kind=$2; shift 2 ;;
    --hostfile) hostfile=$2; shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    --dry-run) dry=1; shift ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d'; exit 0 ;;
    *) echo "scaling.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$mode" in weak|strong|both) ;; *) echo "scaling.sh: --mode weak|strong|both" >&2; exit 2 ;; esac
case "$case_kind" in flume|still) ;; *) echo "scaling.sh: --case flume|still" >&2; exit 2 ;; esac
out=${out:-$build/scaling}
engine=$build/bin/sph-engine
[ -x "$engine" ] || [ "$dry" = 1 ] || { echo "scaling.sh: no $engine (build the sph-engine target)" >&2; exit 2; }
mkdir -p "$out/runs"
: > "$out/scaling.json.tmp"

cores=$(nproc)
root=
[ "$(id -u)" -eq 0 ] && root=" --allow-run-as-root"
launch() {  # launch R: the command prefix that starts R ranks
  local r=$1
  if [ -n "${SLURM_NTASKS:-}" ]; then
    if [ "${LAUNCHER:-mpirun}" = srun ]; then echo "srun --mpi=pmix -n $r"; else echo "mpirun$root -np $r"; fi
  elif [ -n "$hostfile" ]; then
    echo "mpirun$root --hostfile $hostfile --map-by core --bind-to core -np $r"
  else
    local f="mpirun -np $r"
    [ "$r" -gt "$cores" ] && f="$f --oversubscribe"
    [ "$(id -u)" -eq 0 ] && f="$f --allow-run-as-root"
    echo "$f"
  fi
}

# The --set overrides of one run and its record: one definition, in perf_model.py.
model=$here/tests/bench/perf_model.py
sets_for() {  # sets_for MODE SIZE RANKS
  /usr/bin/python3 "$model" sets "$1" "$2" "$3" "$steps" "$dx_weak" "$case_kind"
}

case_file=$here/engine/cases/stokes_flume_2d.json
[ "$case_kind" = still ] && case_file=$here/engine/cases/still_water_2d.json
IFS=, read -r -a rank_list <<< "$ranks"
points=()
[ "$mode" != strong ] && for n in ${per_rank//,/ }; do points+=("weak:$n"); done
[ "$mode" != weak ] && for n in ${total//,/ }; do points+=("strong:$n"); done

echo "scaling.sh: $case_kind, $steps steps, ranks ${ranks}, load average $(cut -d' ' -f1-3 /proc/loadavg), $cores cores"
for rep in $(seq "$repeat"); do
  for pt in "${points[@]}"; do
    m=${pt%%:*}; n=${pt#*:}
    for r in "${rank_list[@]}"; do
      if [ -n "${SLURM_NTASKS:-}" ] && [ "$r" -gt "$SLURM_NTASKS" ]; then
        echo "  skip $m $n on $r ranks: the allocation has $SLURM_NTASKS tasks"; continue
      fi
      dir=$out/runs/${m}_${n}_np${r}_rep${rep}
      mapfile -t sets < <(sets_for "$m" "$n" "$r")
      args=()
      for s in "${sets[@]}"; do args+=(--set "$s"); done
      # shellcheck disable=SC2207
      pre=($(launch "$r"))
      if [ "$dry" = 1 ]; then
        printf '%q ' "${pre[@]}" "$engine" run "$case_file" --out "$dir" --quiet "${args[@]}"; echo; continue
      fi
      rm -rf "$dir"
      load=$(cut -d' ' -f1 /proc/loadavg)
      t0=$(date +%s.%N)
      if ! "${pre[@]}" "$engine" run "$case_file" --out "$dir" --quiet "${args[@]}" > "$dir.log" 2>&1; then
        echo "  $m $n on $r ranks FAILED (see $dir.log)"; tail -3 "$dir.log"; continue
      fi
      t1=$(date +%s.%N)
      /usr/bin/python3 "$model" record "$dir" \
        "{\"mode\": \"$m\", \"size\": $n, \"rep\": $rep, \"load_avg_start\": $load, \"run_s\": $(awk "BEGIN{print $t1 - $t0}")}" \
        >> "$out/scaling.json.tmp"
      echo "  $m $n on $r ranks: $(/usr/bin/python3 -c "import json,sys; r=json.loads(open(sys.argv[1]).readlines()[-1]); print(f\"{r['n_fluid']} fluid, {r['steps']} steps, loop {r['step_loop_time_s']:.2f} s, critical path {r['critical_path_s']:.2f} s\")" "$out/scaling.json.tmp") (load $load)"
    done
  done
done
[ "$dry" = 1 ] && exit 0
mv "$out/scaling.json.tmp" "$out/scaling.json"

# Eqs. (17)-(19) per size, the medians over the repeats, by wall time and by critical path.
/usr/bin/python3 - "$out/scaling.json" <<'PY'
import json, statistics, sys
runs = [json.loads(l) for l in open(sys.argv[1])]
for mode in ("weak", "strong"):
    sizes = sorted({r["size"] for r in runs if r["mode"] == mode})
    for size in sizes:
        rs = [r for r in runs if r["mode"] == mode and r["size"] == size]
        by = {}
        for r in rs:
            by.setdefault(r["ranks"], []).append(r)
        counts = sorted(by)
        med = lambda k, key: statistics.median(x[key] / x["steps"] for x in by[k])
        ref = counts[0]
        label = f"{size / 1000:g}T per rank" if mode == "weak" else f"{size / 1e6:g}M in all"
        print(f"{mode} scaling, {label} (reference {ref} rank{'s' if ref > 1 else ''}; per step; median of {len(by[ref])}):")
        print("  ranks   fluid/rank   T (ms/step)   CP (ms/step)   comm share   " +
              ("e_w (T)  e_w (CP)" if mode == "weak" else "S_s (T)  e_s (T)  S_s (CP)  e_s (CP)"))
        for k in counts:
            T, C = med(k, "step_loop_time_s"), med(k, "critical_path_s")
            Tr, Cr = med(ref, "step_loop_time_s"), med(ref, "critical_path_s")
            x = by[k][0]
            comm = sum(p["comm_time"] for p in x["per_rank"]) / max(1e-12, sum(p["comm_time"] + p["sph_time"] for p in x["per_rank"]))
            line = f"  {k:5d}   {x['n_fluid'] / k:10.0f}   {T * 1e3:11.2f}   {C * 1e3:12.2f}   {comm:10.1%}   "
            if mode == "weak":
                line += f"{Tr / T:7.2f}  {Cr / C:8.2f}"
            else:
                line += f"{ref * Tr / T:7.2f}  {ref * Tr / (k * T):7.2f}  {ref * Cr / C:8.2f}  {ref * Cr / (k * C):8.2f}"
            print(line)
            # where the rank that waited most waited (summary.json comm_phases, ms per step)
            w = max(x["per_rank"], key=lambda q: q["comm_time"])
            if k > 1:
                print("          comm_phases of rank %d (ms/step): " % w["rank"] +
                      ", ".join(f"{n} {v / x['steps'] * 1e3:.2f}" for n, v in w["comm_phases"].items()))
PY
echo "records: $out/scaling.json"
