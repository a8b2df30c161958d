#!/usr/bin/env bash
# Dense-stage benchmark: depth and fuse seconds (from each workspace's run.json) and the depth
# kernel's pixel x hypothesis x view evaluations per second, on the shared scan (24 views
# 800x600, `synth --seed 4`, true cameras, no masks) and, with --buddha, on the real Buddha
# photos with their reference cameras (67 views, --buddha-size px; about 10 min at 800), with
# the 5 x 5 PatchMatch window, cost limit and geometric far candidates `run` gives a capture
# without a face.
# With --baseline BINARY, an older facemvs build runs each case too, on the same capture and
# alternating with this one (same hour, same load), with its own defaults: "slower than
# before" is then a ratio measured in one run, not figures from different days.
# usage: scripts/bench_dense.sh [--method patchmatch|sweep] [--buddha] [--buddha-size PX]
#                               [--baseline BINARY] [--rounds N]
# Work goes to $FACEMVS_BENCH_DIR (default /tmp/facemvs_bench_dense), kept for a look.
set -euo pipefail
cd "$(dirname "$0")/.."
facemvs=$PWD/build/facemvs
shared=${FACEMVS_SHARED_DIR:-$PWD/../shared}
work=${FACEMVS_BENCH_DIR:-/tmp/facemvs_bench_dense}
method=patchmatch buddha=0 buddha_size=800 baseline="" rounds=1
while [ $# -gt 0 ]; do
  case "$1" in
    --method) method=$2; shift 2 ;;
    --buddha) buddha=1; shift ;;
    --buddha-size) buddha_size=$2; shift 2 ;;
    --baseline) baseline=$2; shift 2 ;;
    --rounds) rounds=$2; shift 2 ;;
    *) echo "bench_dense: unknown argument '$1' (see the usage at the top of $0)" >&2; exit 2 ;;
  esac
done
[ -x "$facemvs" ] || { echo "bench_dense: $facemvs is missing; run scripts/setup.sh first" >&2; exit 1; }
if [ -n "$baseline" ] && [ ! -x "$baseline" ]; then
  echo "bench_dense: the baseline '$baseline' is not an executable facemvs; build the older" \
       "commit (e.g. git worktree add, then scripts/setup.sh there) and give its build/facemvs" >&2
  exit 1
fi
mkdir -p "$work"

# Whether facemvs binary $1's subcommand $2 takes option $3 (older builds lack some).
has_option() { "$1" "$2" --help 2>&1 | grep -q -- "$3"; }

# Import the COLMAP model $3 with photos $4 into workspace $2 with binary $1, then depth (with
# any further arguments) and fuse, printed as one line named $5 (the photos' longer side is
# $6 px, 0: as they are).
measure() {
  local bin=$1 ws=$2 model=$3 images=$4 name=$5 size=$6 bench label
  shift 6
  local import_args=() size_args=() depth_args=()
  if [ "$size" != 0 ]; then
    if has_option "$bin" import --max-image-size; then
      import_args=(--max-image-size "$size")
    else
      size_args=(--max-image-size "$size")
    fi
  fi
  if [ "$bin" = "$facemvs" ]; then
    depth_args=(--method "$method" "$@")
    label=$method
  else
    label="baseline $bin, its defaults"
  fi
  rm -rf "$ws"
  "$bin" import --workspace "$ws" --colmap "$model" --images "$images" "${import_args[@]}" \
    > /dev/null 2>"$ws.import.log"
  bench=$("$bin" depth --workspace "$ws" --bench "${size_args[@]}" "${depth_args[@]}" \
            2>"$ws.depth.log" |
          grep -o '[0-9.]* M [a-z x]* evaluations per second' || true)
  "$bin" fuse --workspace "$ws" > /dev/null 2>"$ws.fuse.log"
  /usr/bin/env python3 - "$ws/run.json" "$name" "$label" "$bench" <<'EOF'
import json, sys
path, name, label, bench = sys.argv[1:]
stages = json.load(open(path))["stages"]
last = {s["name"]: s for s in stages}
d, f = last["depth"], last["fuse"]
print(f"{name}, {label}: depth {d['wall_s']:.1f} s (peak {d['peak_memory_mib']:.0f} MiB), "
      f"fuse {f['wall_s']:.1f} s, {f['options']['points']} points; {bench}", flush=True)
EOF
}

# One case ($1 name, $2 workspace stem, then measure's model, photos, size and depth
# arguments), alternating with the baseline over the rounds.
run_case() {
  local name=$1 stem=$2 model=$3 images=$4 size=$5
  shift 5
  for ((r = 1; r <= rounds; ++r)); do
    measure "$facemvs" "$work/${stem}_ws" "$model" "$images" "$name" "$size" "$@"
    if [ -n "$baseline" ]; then
      measure "$baseline" "$work/${stem}_baseline_ws" "$model" "$images" "$name" "$size"
    fi
  done
}

scan=$shared/scans/lee_perry_smith/head.obj
if [ -f "$scan" ]; then
  if [ ! -d "$work/scan/images" ]; then
    "$facemvs" synth --mesh "$scan" --seed 4 --calibration-views 0 --out "$work/scan" > "$work/scan.log" 2>&1
  fi
  run_case "shared scan, 24 views 800x600" scan "$work/scan/sparse" "$work/scan/images" 0
else
  echo "bench_dense: skipped the scan: $scan is absent"
fi

if [ "$buddha" = 1 ]; then
  root=$shared/real/buddha
  if [ -d "$root/images" ]; then
    # The window, cost limit and far candidates `run` gives a capture without a face (kObject* in
    # src/pipeline/run.cc; the sweep has its own).
    object_window=()
    [ "$method" = patchmatch ] && object_window=(--window-radius 2 --window-step 1 --max-cost 0.6
                                             --geometric-far-directions 4 --align-window-radius 2)
    run_case "Buddha, 67 real photos at ${buddha_size} px" buddha "$root/reference_sparse" \
      "$root/images" "$buddha_size" "${object_window[@]}"
  else
    echo "bench_dense: skipped the Buddha photos: $root is absent"
  fi
fi
