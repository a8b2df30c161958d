#!/usr/bin/env bash
# Installs every Debian 12 package facemvs needs (idempotent), then configures and builds
# into build/. Nothing is downloaded at build or run time beyond these packages.
set -euo pipefail

cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake pkg-config git
  libopencv-dev libeigen3-dev libceres-dev
  colmap
  libdlib-dev libdlib-data
  libcgal-dev libopenmesh-dev
  libembree-dev libosmesa6-dev
  libhdf5-dev libtbb-dev
  libcli11-dev nlohmann-json3-dev
  libgtest-dev libbenchmark-dev
  python3 python3-numpy python3-skimage
  chromium
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

BUILD_TYPE="${FACEMVS_BUILD_TYPE:-Release}"
cmake -S . -B build -DCMAKE_BUILD_TYPE="$BUILD_TYPE" ${FACEMVS_CMAKE_ARGS:-} > build.log 2>&1 \
  || { cat build.log; echo "setup: cmake configure failed (log above)"; exit 1; }
cmake --build build -j"$(nproc)" >> build.log 2>&1 \
  || { tail -50 build.log; echo "setup: build failed (see build.log)"; exit 1; }
echo "setup: built build/facemvs"
