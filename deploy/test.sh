#!/usr/bin/env bash
# Sets up (packages, build) and runs the whole test suite with ctest.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
"$here/deploy/setup.sh"
ctest --test-dir "$here/build" --output-on-failure -j"$(nproc)" "$@"
