#!/usr/bin/env bash
# Before/after bits for a refactor (issue 20): the study's cheapest cases and one case of each kind
# (a piston, a free body, 3D), run with two engine builds; each case's gauges.csv must be
# byte-identical and every snapshot h5diff-equal. A case file the old engine cannot read (a key
# added since) is given to both without its accuracy_target.
#   tests/bench/before_after.sh OLD_ENGINE NEW_ENGINE [WORK_DIR]    env: NP_NEW (1: the new engine's ranks)
set -uo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
old=$1 new=$2 work=${3:-$(mktemp -d)}
np=${NP_NEW:-1}
cases="$here/engine/cases"
mkdir -p "$work" && cd "$work" || exit 2
status=0
run() {  # name case sets...
  local n=$1 c=$2; shift 2
  local s=() x; for x in "$@"; do s+=(--set "$x"); done
  /usr/bin/python3 -c "import json,sys; d=json.load(open(sys.argv[1])); d.pop('accuracy_target', None); json.dump(d, open(sys.argv[2], 'w'))" \
    "$cases/$c.json" "$n.json"
  rm -rf "old_$n" "new_$n"
  "$old" run "$n.json" --out "old_$n" "${s[@]}" --quiet &
  if [ "$np" -gt 1 ]; then
    mpirun --allow-run-as-root --oversubscribe -np "$np" "$new" run "$n.json" --out "new_$n" "${s[@]}" --quiet &
  else
    "$new" run "$n.json" --out "new_$n" "${s[@]}" --quiet &
  fi
  wait
  local r=same f
  cmp -s "old_$n/gauges.csv" "new_$n/gauges.csv" || { r="gauges.csv differs"; status=1; }
  for f in "old_$n"/*.h5; do
    h5diff -q "$f" "new_$n/$(basename "$f")" >/dev/null 2>&1 || { r="$r; $(basename "$f") differs"; status=1; }
  done
  echo "$n: $r ($(ls "old_$n"/*.h5 2>/dev/null | wc -l) snapshots)"
}
run mm24 martin_moyce_2d time.end=0.2 output.gauge_interval=0.001 physics.alpha=0.01 particle_spacing=0.0047625
run db25 dam_break_2d time.end=1.92 output.gauge_interval=0.001 physics.alpha=0.01 particle_spacing=0.04
run db50 dam_break_2d time.end=1.92 output.gauge_interval=0.001
run sw10 still_water_2d time.end=5 output.gauge_interval=0.01 particle_spacing=0.05
run wedge02 wedge_entry_2d time.end=0.02 particle_spacing=0.02
run flume stokes_flume_2d time.end=1.0 particle_spacing=0.05
run db3d10 dam_break_3d time.end=0.5 particle_spacing=0.1
echo "before_after: $([ $status = 0 ] && echo 'all bitwise equal' || echo 'DIFFERENCES') (in $work)"
exit $status
