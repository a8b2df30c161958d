#!/usr/bin/env bash
# texture/clients: a small capture reconstructed by `facemvs run`, its outputs read by trimesh
# and the glTF checked by the Khronos validator. Both come from scripts/setup.sh.
# usage: run_clients_test.sh FACEMVS TOOLS_DIR SCRATCH
set -euo pipefail
facemvs=$1 tools=$2 scratch=$3
python="$tools/venv/bin/python"
modules="$tools/node/node_modules"
if ! "$python" -c "import trimesh" 2>/dev/null; then
  echo "texture/clients: trimesh is missing from $tools/venv; run scripts/setup.sh (it needs PyPI)." >&2
  exit 1
fi
if [ ! -d "$modules/gltf-validator" ] || ! command -v node > /dev/null; then
  echo "texture/clients: node or gltf-validator is missing from $tools/node; run scripts/setup.sh (it needs npm)." >&2
  exit 1
fi
rm -rf "$scratch" && mkdir -p "$scratch"
"$facemvs" -q synth --builtin --views 12 --size 640x480 --calibration-views 0 --out "$scratch/capture"
"$facemvs" -q run "$scratch/capture/images" --workspace "$scratch/ws" --cameras-from import \
  --import "$scratch/capture/sparse" --holdout 4 --model none > /dev/null
"$python" "$(dirname "$0")/check_outputs.py" "$scratch/ws"
node "$(dirname "$0")/validate_gltf.mjs" "$modules" "$scratch/ws/texture/face.glb"
rm -rf "$scratch"
