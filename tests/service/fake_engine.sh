#!/usr/bin/env bash
# A stand-in for `sph-engine run CASE.json --out DIR [--quiet]` used by the service tests.
# Run under mpirun, every rank sleeps through the same steps; rank 0 alone writes the outputs
# the real engine writes (telemetry.ndjson, gauges.csv, summary.json, a snapshot, XDMF).
#
# Its behaviour comes from the case's "description", e.g. "fake:steps=40,sleep=0.02,exit=3":
#   steps=N     telemetry steps (default 20)          sleep=S   seconds per step (default 0.05)
#   exit=N      exit code at the end (default 0)      hang=1    ignore SIGTERM (needs KILL)
#   torn=1      leave a half-written last line        badline=1 write one malformed line
# Rank r's sph_time at step i is 1e-3 * (1 + 0.25 r + 0.01 (i mod 7)); the summary's per-rank
# totals are the exact sums of what the telemetry says, so tests can compare the two.
set -u
if [[ "${1:-}" == "--version" ]]; then echo "fake-sph-engine 0.0"; exit 0; fi
if [[ "${1:-}" != "run" || $# -lt 4 || "${3:-}" != "--out" ]]; then
  echo "usage: fake_engine.sh run CASE.json --out DIR [--quiet]" >&2; exit 2
fi
case_file=$2; out=$4
rank=${OMPI_COMM_WORLD_RANK:-0}; size=${OMPI_COMM_WORLD_SIZE:-1}
[[ -r "$case_file" ]] || { echo "cannot read $case_file" >&2; exit 2; }

desc=$(grep -o '"description": *"[^"]*"' "$case_file" | head -1 | sed 's/.*: *"\(.*\)"/\1/')
t_end=$(grep -o '"end": *[-0-9.eE+]*' "$case_file" | head -1 | sed 's/.*: *//')
t_end=${t_end:-1}
steps=20; sleep_s=0.05; code=0; hang=0; torn=0; badline=0
if [[ "$desc" == fake:* ]]; then
  IFS=',' read -ra kv <<< "${desc#fake:}"
  for pair in "${kv[@]}"; do
    case "${pair%%=*}" in
      steps) steps=${pair#*=} ;; sleep) sleep_s=${pair#*=} ;; exit) code=${pair#*=} ;;
      hang) hang=${pair#*=} ;; torn) torn=${pair#*=} ;; badline) badline=${pair#*=} ;;
    esac
  done
fi
if [[ "$hang" == 1 ]]; then trap '' TERM; fi
echo "fake engine rank $rank/$size: $steps steps of ${sleep_s}s, exit $code" >&2

if [[ "$rank" != 0 ]]; then
  for ((i = 1; i <= steps; i++)); do sleep "$sleep_s"; done
  exit "$code"
fi

tele="$out/telemetry.ndjson"
: > "$tele"
echo "t,front,p_wall" > "$out/gauges.csv"
line() {  # step i -> one telemetry line
  awk -v i="$1" -v n="$steps" -v R="$size" -v te="$t_end" 'BEGIN {
    dt = te / n; t = i * dt;
    printf "{\"step\": %d, \"t\": %.9g, \"dt\": %.9g, \"wall_time\": %.9g, \"ranks\": [", i, t, dt, 0.002 + 0.0001 * (i % 3);
    for (r = 0; r < R; r++) {
      s = 1e-3 * (1 + 0.25 * r + 0.01 * (i % 7));
      printf "%s{\"rank\": %d, \"sph_time\": %.9g, \"sph_cpu\": %.9g, \"comm_time\": %.9g, \"lb_time\": %.9g, \"n_fluid\": %d, \"n_wall\": %d, \"n_interp\": %d, \"n_halo\": %d, \"bounds\": {\"min\": [%g, 0], \"max\": [%g, 1]}}",
        (r ? ", " : ""), r, s, 0.9 * s, 2e-4, 1e-5, 1000 + 10 * r + i, 200, 200, 50, r, r + 1;
    }
    printf "]}\n";
  }'
}
for ((i = 1; i <= steps; i++)); do
  sleep "$sleep_s"
  if [[ "$torn" == 1 && "$i" == "$steps" ]]; then
    line "$i" | head -c 40 >> "$tele"
  else
    line "$i" >> "$tele"
  fi
  if [[ "$badline" == 1 && "$i" == 2 ]]; then echo '{"step": "two", oops' >> "$tele"; fi
  awk -v i="$i" -v n="$steps" -v te="$t_end" 'BEGIN { printf "%.9g,%.6g,%.6g\n", i * te / n, 0.5 + 0.01 * i, 1000 + i }' >> "$out/gauges.csv"
done
printf 'HDF5-fake' > "$out/particles_00000.h5"
echo '<?xml version="1.0"?><Xdmf Version="3.0"></Xdmf>' > "$out/particles.xdmf"
status=completed; [[ "$code" == 3 ]] && status=unstable; [[ "$code" != 0 && "$code" != 3 ]] && status=failed
awk -v n="$steps" -v R="$size" -v te="$t_end" -v st="$status" 'BEGIN {
  printf "{\"status\": \"%s\", \"steps\": %d, \"sim_time\": %.9g, \"wall_time_s\": %.9g, \"ranks\": %d, \"threads_per_rank\": 1, \"n_fluid\": %d, \"n_wall\": 200, \"core_us_per_particle_step\": 1.5, \"resolved_case\": {}, \"per_rank\": [", st, n, te, 0.05 * n, R, 1000 * R;
  for (r = 0; r < R; r++) {
    tot = 0; for (i = 1; i <= n; i++) tot += 1e-3 * (1 + 0.25 * r + 0.01 * (i % 7));
    printf "%s{\"rank\": %d, \"sph_time\": %.12g, \"comm_time\": %.12g, \"sph_cpu\": %.12g, \"n_fluid\": %d}", (r ? ", " : ""), r, tot, 2e-4 * n, 0.9 * tot, 1000 + 10 * r + n;
  }
  printf "]}\n";
}' > "$out/summary.json"
echo "fake engine: done, exit $code" >&2
exit "$code"
