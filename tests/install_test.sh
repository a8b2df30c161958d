#!/usr/bin/env bash
# `cmake --install` into a temporary prefix: the face model and its licence land in
# PREFIX/share/facemvs, within the 15 MB budget, and the installed binary finds the model
# there without flags.
set -euo pipefail
build=$1
out=$2
rm -rf "$out"
mkdir -p "$out"
cmake --install "$build" --prefix "$out/prefix" > "$out/install.log"
bin="$out/prefix/bin/facemvs"
model="$out/prefix/share/facemvs/ict_face_light.h5"
test -x "$bin" || { echo "FAIL: no installed binary at $bin"; exit 1; }
test -f "$model" || { echo "FAIL: the model is not installed at $model"; exit 1; }
test -f "$out/prefix/share/facemvs/ICT_FaceKit_LICENSE.txt" || { echo "FAIL: no licence"; exit 1; }
size=$(stat -c %s "$model")
[ "$size" -le 15000000 ] || { echo "FAIL: the model is $size bytes (budget 15 MB)"; exit 1; }
help=$(env -u FACEMVS_MODEL "$bin" run --help)
grep -qF "$model" <<< "$help" || { echo "FAIL: run --help does not name $model"; exit 1; }
mkdir -p "$out/ws"
err=$(env -u FACEMVS_MODEL "$bin" -q fit --workspace "$out/ws" 2>&1 || true)
grep -q "landmarks3d.txt" <<< "$err" || { echo "FAIL: fit did not load the model: $err"; exit 1; }
echo "installed: $model ($size bytes), found by $bin"
rm -rf "$out"
