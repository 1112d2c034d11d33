#!/usr/bin/env bash
# Runs one libFuzzer target for a fixed time over the committed seed corpus.
#   tests/fuzz/run.sh TARGET SECONDS [libFuzzer flags...]     TARGET: case | telemetry | api
# New interesting inputs go to $SPH_FUZZ_WORK/corpus/TARGET (kept between runs, never into the
# committed corpus), crashes to $SPH_FUZZ_WORK/artifacts/TARGET/crash-*. Exit status non-zero
# on a crash, a sanitizer report, a leak or a timeout (libFuzzer's own codes).
# Environment: SPH_FUZZ_BUILD (default <repo>/build-fuzz, from build.sh), SPH_FUZZ_WORK
# (default $SPH_FUZZ_BUILD/work), SPH_FUZZ_JOBS (parallel fuzzing processes, default 1),
# SPH_FUZZ_FRESH=1 (forget the work corpus and old crashes first).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
if [ $# -lt 2 ]; then
  echo "usage: $0 TARGET SECONDS [libFuzzer flags...]" >&2
  exit 2
fi
target=$1 seconds=$2
shift 2
build=${SPH_FUZZ_BUILD:-$root/build-fuzz}
work=${SPH_FUZZ_WORK:-$build/work}
bin=$build/bin/fuzz_$target
[ -x "$bin" ] || { echo "no $bin: run tests/fuzz/build.sh first" >&2; exit 2; }
# SPH_FUZZ_FRESH=1 (ctest): start from the committed seeds alone, with no old crash files.
[ "${SPH_FUZZ_FRESH:-0}" = 1 ] && rm -rf "$work/corpus/$target" "$work/artifacts/$target"
mkdir -p "$work/corpus/$target" "$work/artifacts/$target"
args=(-max_total_time="$seconds" -timeout=30 -rss_limit_mb=2048 -max_len=16384
      -print_final_stats=1 -artifact_prefix="$work/artifacts/$target/")
[ -f "$here/dict/$target.dict" ] && args+=(-dict="$here/dict/$target.dict")
jobs=${SPH_FUZZ_JOBS:-1}
if [ "$jobs" -gt 1 ]; then
  # -fork: crashes do not stop the run; every one is kept in the artifacts folder.
  args+=(-fork="$jobs" -ignore_crashes=1)
fi
# The targets' scratch folders (fuzz_support.hpp scratch_dir: the api target's SQLite store and
# case files) in memory where there is /dev/shm: the harness needs no durability, and on a disk
# that other jobs are flushing, the store's WAL checkpoint fsync stalled a request past the 5 s
# answer bound (reproduced with `dd ... conv=fsync` loops beside the run; alone it answers in
# 105 ms). SPH_FUZZ_TMPDIR overrides.
if [ -n "${SPH_FUZZ_TMPDIR:-}" ]; then export TMPDIR=$SPH_FUZZ_TMPDIR
elif [ -d /dev/shm ] && [ -w /dev/shm ]; then export TMPDIR=/dev/shm
fi
cd "$work"
touch "$work/$target.log.start"
set +e
"$bin" "${args[@]}" "$@" "$work/corpus/$target" "$here/corpus/$target" >"$work/$target.log" 2>&1
rc=$?
set -e
grep -aE "^(#[0-9]+ +(INITED|DONE)|stat::|==[0-9]+==ERROR|==fuzz finding==|SUMMARY:|artifact_prefix|Done )" "$work/$target.log" | cut -c1-2000 || true
crashes=$(find "$work/artifacts/$target" -type f -newer "$work/$target.log.start" | wc -l)
echo "fuzz $target: exit $rc after ${seconds} s, $crashes new file(s) in $work/artifacts/$target (full log: $work/$target.log)"
if [ "$rc" -ne 0 ]; then
  echo "reproduce: $bin <crash file>; keep it as tests/fuzz/crashes/$target/<name>" >&2
fi
exit "$rc"
