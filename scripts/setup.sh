#!/usr/bin/env bash
# Installs every Debian 12 package facemvs needs (idempotent), then configures and builds
# into build/. Nothing is downloaded at build or run time beyond these packages.
set -euo pipefail

cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libopencv-dev libeigen3-dev libceres-dev libgoogle-glog-dev
  colmap
  libdlib-dev libdlib-data
  libcgal-dev libopenmesh-dev
  libembree-dev libosmesa6-dev
  libhdf5-dev libtbb-dev
  libavformat-dev libavcodec-dev libavutil-dev libswscale-dev
  libcli11-dev nlohmann-json3-dev
  slurm-wlm munge
  libgtest-dev libbenchmark-dev
  python3 python3-numpy python3-skimage python3-pil python3-venv python3-pip
  chromium libjs-three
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

# Test-only clients of the outputs: trimesh from PyPI (not packaged in Debian 12) in a venv
# that also sees Debian's numpy and Pillow, and the Khronos glTF validator from npm. The
# tool itself never needs them; a failure here only warns, and texture/clients says so.
TOOLS=.tools
if ! "$TOOLS/venv/bin/python" -c "import trimesh" 2>/dev/null; then
  { python3_sys=/usr/bin/python3 && "$python3_sys" -m venv --system-site-packages "$TOOLS/venv" &&
    "$TOOLS/venv/bin/pip" install -q --disable-pip-version-check "trimesh==5.2.5"; } \
    || echo "setup: warning: could not install trimesh from PyPI (texture/clients will fail)"
fi
if [ ! -d "$TOOLS/node/node_modules/gltf-validator" ]; then
  if ! command -v npm > /dev/null; then
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends nodejs npm
  fi
  { mkdir -p "$TOOLS/node" &&
    npm install --silent --no-audit --no-fund --prefix "$TOOLS/node" gltf-validator@2.0.0-dev.3.10; } \
    || echo "setup: warning: could not install gltf-validator from npm (texture/clients will fail)"
fi

BUILD_TYPE="${FACEMVS_BUILD_TYPE:-Release}"
# Ninja: a file compiles as soon as its own inputs are ready, not after every library its
# target links (Make's order), which keeps both cores busy. A build/ made earlier keeps its
# generator (CMake refuses to switch one).
GENERATOR=(-G Ninja)
if [ -f build/CMakeCache.txt ] && ! grep -q "^CMAKE_GENERATOR:INTERNAL=Ninja$" build/CMakeCache.txt; then
  GENERATOR=()
fi
cmake -S . -B build "${GENERATOR[@]}" -DCMAKE_BUILD_TYPE="$BUILD_TYPE" ${FACEMVS_CMAKE_ARGS:-} > build.log 2>&1 \
  || { cat build.log; echo "setup: cmake configure failed (log above)"; exit 1; }
cmake --build build -j"$(nproc)" >> build.log 2>&1 \
  || { tail -50 build.log; echo "setup: build failed (see build.log)"; exit 1; }
echo "setup: built build/facemvs"
