#!/usr/bin/env bash
# The main job, through the case service: starts sph-service on 127.0.0.1:8080 (unless one is
# already answering there), submits the seed paper's 2D dam break (engine/cases/dam_break_2d.json)
# on 2 MPI ranks at 0.025 m (3,200 particles, about a minute here), follows its progress, prints
# the summary, the case's address and how its front compares with Martin & Moyce. The service
# keeps running afterwards. The paper's full 0.01 m case is one --set away:
#   deploy/run-dam-break.sh --set particle_spacing=0.01
# Extra arguments go to `sph-service submit` (e.g. --set time.end=1.0).
# Without the service (engine alone): SPH_DIRECT=1 deploy/run-dam-break.sh
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
data=${SPH_DATA:-$here/out/sph-data}
listen=${SPH_LISTEN:-127.0.0.1:8080}
ranks=${SPH_RANKS:-2}
ref="$here/../shared/reference/dambreak_front_martin_moyce_n2-2_table2.csv"
case_file="$here/engine/cases/dam_break_2d.json"
mkdir -p "$data"

if [ -n "${SPH_DIRECT:-}" ]; then
  out="$here/out/dam_break_2d"
  flags=(--oversubscribe)
  [ "$(id -u)" -eq 0 ] && flags+=(--allow-run-as-root)
  mpirun "${flags[@]}" -np "$ranks" "$here/build/bin/sph-engine" run "$case_file" --out "$out" \
    --set particle_spacing=0.025 "$@"
else
  if ! curl -fs "http://$listen/api/v1/health" >/dev/null 2>&1; then
    nohup "$here/build/bin/sph-service" --data "$data" --listen "$listen" >"$data/service.log" 2>&1 &
    echo "started sph-service (pid $!) on http://$listen, data in $data, log $data/service.log"
    for _ in $(seq 50); do curl -fs "http://$listen/api/v1/health" >/dev/null 2>&1 && break; sleep 0.2; done
  fi
  log=$(mktemp)
  "$here/build/bin/sph-service" submit "$case_file" --data "$data" --url "http://$listen" --ranks "$ranks" \
    --set particle_spacing=0.025 "$@" | tee "$log"
  id=$(grep -o '/api/v1/cases/[0-9]*' "$log" | head -1 | grep -o '[0-9]*$')
  rm -f "$log"
  out="$data/cases/$id"
  echo "the case's page: http://$listen/cases/$id  (enter the token from $data/token once)"
  echo "the service is still running: stop it with  pkill -f 'sph-service --data $data'"
fi
echo "results in $out: summary.json, gauges.csv, telemetry.ndjson, particles_*.h5 (open particles.xdmf in ParaView)"
if [ -f "$ref" ] && [ -f "$out/gauges.csv" ]; then /usr/bin/python3 "$here/deploy/compare_front.py" "$out"; fi
