#!/usr/bin/env bash
# Dense-stage benchmark: depth and fuse seconds (from each workspace's run.json) and the depth
# kernel's pixel x hypothesis x view evaluations per second, on the shared scan (24 views
# 800x600, `synth --seed 4`, true cameras, no masks) and, with --buddha, on the real Buddha
# photos with their reference cameras (67 views, --buddha-size px; about 10 min at 800), with
# the 5 x 5 PatchMatch window and cost limit `run` gives a capture without a face.
# usage: scripts/bench_dense.sh [--method patchmatch|sweep] [--buddha] [--buddha-size PX]
# Work goes to $FACEMVS_BENCH_DIR (default /tmp/facemvs_bench_dense), kept for a look.
set -euo pipefail
cd "$(dirname "$0")/.."
facemvs=$PWD/build/facemvs
shared=${FACEMVS_SHARED_DIR:-$PWD/../shared}
work=${FACEMVS_BENCH_DIR:-/tmp/facemvs_bench_dense}
method=patchmatch buddha=0 buddha_size=800
while [ $# -gt 0 ]; do
  case "$1" in
    --method) method=$2; shift 2 ;;
    --buddha) buddha=1; shift ;;
    --buddha-size) buddha_size=$2; shift 2 ;;
    *) echo "bench_dense: unknown argument '$1' (see the usage at the top of $0)" >&2; exit 2 ;;
  esac
done
[ -x "$facemvs" ] || { echo "bench_dense: $facemvs is missing; run scripts/setup.sh first" >&2; exit 1; }
mkdir -p "$work"

# depth (with any further arguments) then fuse on workspace $2, printed as one line named $1.
measure() {
  local name=$1 ws=$2 bench
  shift 2
  bench=$("$facemvs" depth --workspace "$ws" --method "$method" --bench "$@" 2>"$ws.depth.log" |
          grep -o '[0-9.]* M pixel x hypothesis x view evaluations per second')
  "$facemvs" fuse --workspace "$ws" > /dev/null 2>"$ws.fuse.log"
  /usr/bin/env python3 - "$ws/run.json" "$name" "$method" "$bench" <<'EOF'
import json, sys
path, name, method, bench = sys.argv[1:]
stages = json.load(open(path))["stages"]
last = {s["name"]: s for s in stages}
d, f = last["depth"], last["fuse"]
print(f"{name}, {method}: depth {d['wall_s']:.1f} s (peak {d['peak_memory_mib']:.0f} MiB), "
      f"fuse {f['wall_s']:.1f} s, {f['options']['points']} points; {bench}")
EOF
}

scan=$shared/scans/lee_perry_smith/head.obj
if [ -f "$scan" ]; then
  if [ ! -d "$work/scan/images" ]; then
    "$facemvs" synth --mesh "$scan" --seed 4 --calibration-views 0 --out "$work/scan" > "$work/scan.log" 2>&1
  fi
  rm -rf "$work/scan_ws"
  "$facemvs" import --workspace "$work/scan_ws" --colmap "$work/scan/sparse" \
    --images "$work/scan/images" > /dev/null 2>>"$work/scan.log"
  measure "shared scan, 24 views 800x600" "$work/scan_ws"
else
  echo "bench_dense: skipped the scan: $scan is absent"
fi

if [ "$buddha" = 1 ]; then
  root=$shared/real/buddha
  if [ -d "$root/images" ]; then
    rm -rf "$work/buddha_ws"
    "$facemvs" import --workspace "$work/buddha_ws" --colmap "$root/reference_sparse" \
      --images "$root/images" --max-image-size "$buddha_size" > /dev/null 2>"$work/buddha.log"
    # The window and cost limit `run` gives a capture without a face (kObject* in
    # src/pipeline/run.cc; the sweep has its own).
    object_window=()
    [ "$method" = patchmatch ] && object_window=(--window-radius 2 --window-step 1 --max-cost 0.6)
    measure "Buddha, 67 real photos at ${buddha_size} px" "$work/buddha_ws" "${object_window[@]}"
  else
    echo "bench_dense: skipped the Buddha photos: $root is absent"
  fi
fi
