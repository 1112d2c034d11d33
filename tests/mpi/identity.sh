#!/usr/bin/env bash
# Runs a case on NP ranks and compares every snapshot (h5diff) and gauges.csv (cmp) with the
# 1-rank reference in REF. EXPECT=same (default) passes when all are identical; EXPECT=differ
# passes when the run fails or anything differs (fault-injection tests).
#   identity.sh NP CASE REF OUT [--set ...]...        with ENGINE and MPIRUN in the environment
set -uo pipefail
np=$1 case=$2 ref=$3 out=$4
shift 4
rm -rf "$out"
# shellcheck disable=SC2086
timeout 300 $MPIRUN -np "$np" "$ENGINE" run "$case" --out "$out" --quiet "$@"
rc=$?
same=1
if [ $rc -ne 0 ]; then
  echo "run on $np ranks exited with $rc"
  same=0
else
  n=0
  for f in "$ref"/particles_*.h5; do
    n=$((n + 1))
    if ! h5diff -q "$f" "$out/$(basename "$f")"; then
      echo "differs: $(basename "$f")"
      same=0
    fi
  done
  [ "$n" -gt 0 ] || { echo "no reference snapshots in $ref"; exit 1; }
  cmp -s "$ref/gauges.csv" "$out/gauges.csv" || { echo "differs: gauges.csv"; same=0; }
  echo "compared $n snapshots and gauges.csv on $np ranks: $([ $same = 1 ] && echo identical || echo different)"
fi
if [ "${EXPECT:-same}" = same ]; then [ $same = 1 ]; else [ $same = 0 ]; fi
