#!/usr/bin/env bash
# Installs every Debian package the project needs and builds it. Safe to run again.
#   deploy/setup.sh            install packages (if missing) and build into build/
#   SPH_BUILD_TYPE=Debug deploy/setup.sh
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
packages=(
  build-essential cmake pkg-config git curl time
  openmpi-bin libopenmpi-dev
  libeigen3-dev
  libhdf5-openmpi-dev hdf5-tools
  nlohmann-json3-dev
  libgtest-dev googletest
  libsqlite3-dev sqlite3
  libcpp-httplib-dev libcli11-dev libssl-dev
  python3-matplotlib python3-numpy python3-h5py python3-jsonschema
  chromium
  clang libclang-rt-14-dev
  slurmctld slurmd slurm-client munge
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Node.js and npm for the web page: Debian's packages unless a node with npm is already installed
# (a machine's own Node.js build bundles npm and conflicts with Debian's npm package).
command -v node >/dev/null && command -v npm >/dev/null || missing+=(nodejs npm)
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
# The service's web page (service/web): dependencies from the committed lock file, then the
# build into service/web/dist (both safe to re-run; npm ci replaces node_modules).
(cd "$here/service/web" && npm ci --no-audit --no-fund --loglevel=error && npm run build --silent)
cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE="${SPH_BUILD_TYPE:-Release}" >/dev/null
cmake --build "$here/build" -j"$(nproc)"
echo "setup: built $here/build/bin/sph-engine"
