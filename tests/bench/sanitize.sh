#!/usr/bin/env bash
# A CI-sized run under AddressSanitizer and UndefinedBehaviorSanitizer: configures BUILD_DIR
# (default build-sanitize) with -DSPH_SANITIZE="address;undefined" (RelWithDebInfo, no
# -march=native), builds the engine, the service and the unit tests, and runs
#   - every unit test (ctest -L unit: GoogleTest units, engine CLI, contract tests);
#   - the snapshot unit tests at 2 and 3 ranks, and the 2D identity tests at 1, 2 and 3 ranks
#     (ctest -L mpi -R 'unit_snapshot|reference_2d|identity_2d_(np1|mid_fluid|auto_np3)');
#   - and, with SERVICE=1, ctest -L service (long: the service tests build for minutes here).
# Any sanitizer report aborts the program (-fno-sanitize-recover=all), so the test fails; the
# reports are collected from the test logs into BUILD_DIR/sanitizer-reports.txt.
# Leak checking is off: Open MPI's own allocations at MPI_Finalize would fill the report.
#   tests/bench/sanitize.sh [BUILD_DIR]        env: JOBS (2) SERVICE (0) QUICK (0)
set -uo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
build=${1:-$here/build-sanitize}
jobs=${JOBS:-2}
cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSPH_NATIVE=OFF \
  -DSPH_SANITIZE="address;undefined" >/dev/null || exit 2
# QUICK=1: the engine and its unit tests only (no service, no CLI or contract tests).
targets=(sph-engine sph-unit-tests)
[ "${QUICK:-0}" = 1 ] || targets+=(sph-engine-tests sph-service)
[ "${SERVICE:-0}" = 1 ] && targets+=(sph-service-tests)
unit_skip='^$'
[ "${QUICK:-0}" = 1 ] && unit_skip='^(Cli|schemas)'

# Set before the build: gtest_discover_tests runs each test binary (--gtest_list_tests) at build
# time, and LeakSanitizer's report at its exit (Open MPI's allocations) failed that discovery.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:halt_on_error=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
cmake --build "$build" --target "${targets[@]}" -j"$jobs" || exit 2

cd "$build" || exit 2
status=0
# schemas.api_answers starts sph-service with the fake engine; the unit label holds it too.
ctest -L unit -E "$unit_skip" -j"$jobs" --output-on-failure --timeout 600 --output-log "$build/sanitize-unit.log" || status=1
ctest -L mpi -R 'unit_snapshot|reference_2d|identity_2d_np1|identity_2d_mid_fluid|identity_2d_auto_np3' \
  -j"$jobs" --output-on-failure --timeout 900 --output-log "$build/sanitize-mpi.log" || status=1
if [ "${SERVICE:-0}" = 1 ]; then
  ctest -L service -j"$jobs" --output-on-failure --timeout 600 --output-log "$build/sanitize-service.log" || status=1
fi
grep -h -E "ERROR: AddressSanitizer|runtime error:|SUMMARY: (Address|UndefinedBehavior)Sanitizer" \
  "$build"/sanitize-*.log 2>/dev/null | sort | uniq -c >"$build/sanitizer-reports.txt"
echo "sanitize: $(wc -l <"$build/sanitizer-reports.txt") distinct sanitizer report lines (in $build/sanitizer-reports.txt); tests $([ $status = 0 ] && echo passed || echo FAILED)"
cat "$build/sanitizer-reports.txt"
exit $status
