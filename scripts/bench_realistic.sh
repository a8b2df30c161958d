#!/usr/bin/env bash
# The real-photos issue's first must-show, measured: `synth --realistic` captures (a phone in a
# room: sheen, motion between shots, exposure, defocus, noise, JPEG) at 1600x1200, over 180
# degrees, no calibration, of the shared scan and of 3DMM identities 1 and 2; each through
# `run` by its default route (cameras from the photos), then `eval` of the recovered cameras
# and of the fused cloud against the truth (camera centres aligned, then ICP); the cameras the
# dense stages refine on the face are also measured against each shot's camera relative to the
# subject (synth's truth/sparse_subject: the subject moves between shots). One line per
# capture, with the floors: 10 views <= 0.2 degrees, <= 0.3 mm, recall at 1 mm >= 0.85;
# 24 views <= 0.1 degrees, <= 0.15 mm.
# usage: scripts/bench_realistic.sh [--views N] [--cases scan,1,2] [--scan-seed S]
# About 5 min per 10-view capture on the 2-core machine. Work goes to $FACEMVS_BENCH_DIR
# (default /tmp/facemvs_bench_realistic), kept for a look.
set -euo pipefail
cd "$(dirname "$0")/.."
facemvs=$PWD/build/facemvs
shared=${FACEMVS_SHARED_DIR:-$PWD/../shared}
model=${FACEMVS_MODEL:-$PWD/models/ict_face_light.h5}
work=${FACEMVS_BENCH_DIR:-/tmp/facemvs_bench_realistic}
views=10 cases=scan,1,2 scan_seed=5
while [ $# -gt 0 ]; do
  case "$1" in
    --views) views=$2; shift 2 ;;
    --cases) cases=$2; shift 2 ;;
    --scan-seed) scan_seed=$2; shift 2 ;;
    *) echo "bench_realistic: unknown argument '$1' (see the usage at the top of $0)" >&2; exit 2 ;;
  esac
done
[ -x "$facemvs" ] || { echo "bench_realistic: $facemvs is missing; run scripts/setup.sh first" >&2; exit 1; }
[ -f "$model" ] || { echo "bench_realistic: the face model '$model' is missing" >&2; exit 1; }
mkdir -p "$work"

IFS=, read -r -a case_list <<< "$cases"
for c in "${case_list[@]}"; do
  if [ "$c" = scan ]; then
    scan=$shared/scans/lee_perry_smith/head.obj
    if [ ! -f "$scan" ]; then
      echo "bench_realistic: skipped the scan: $scan is absent"
      continue
    fi
    subject=(--mesh "$scan") seed=$scan_seed name="shared scan (seed $scan_seed)"
  elif [[ "$c" =~ ^[0-9]+$ ]]; then
    subject=(--model "$model" --identity-seed "$c") seed=$c name="3DMM identity $c"
  else
    echo "bench_realistic: unknown case '$c' (scan or an identity number)" >&2
    exit 2
  fi
  cap=$work/${c}_${views}_cap ws=$work/${c}_${views}_ws
  if [ ! -d "$cap/truth/sparse_subject" ]; then
    rm -rf "$cap"
    "$facemvs" synth "${subject[@]}" --seed "$seed" --views "$views" --size 1600x1200 \
      --calibration-views 0 --realistic --out "$cap" > "$cap.log" 2>&1
  fi
  rm -rf "$ws"
  start=$SECONDS
  rc=0
  "$facemvs" run "$cap/images" --workspace "$ws" --model "$model" > "$ws.log" 2>&1 || rc=$?
  seconds=$((SECONDS - start))
  if [ "$rc" != 0 ]; then
    echo "$name, $views views: run failed (exit $rc): $(tail -1 "$ws.log")"
    continue
  fi
  "$facemvs" eval --reference "$cap/truth/mesh.obj" --target "$ws/fused.ply" --cameras "$cap/sparse" \
    --estimated-cameras "$ws/sparse" --align cameras+icp --out "$ws/bench_eval.json" \
    > /dev/null 2>"$ws.eval.log"
  # The subject moves between shots: the cameras the dense stages use (refined on the face,
  # dense/sparse) against each shot's camera relative to the subject; cameras only, the fused
  # cloud was measured above.
  "$facemvs" eval --cameras "$cap/truth/sparse_subject" --estimated-cameras "$ws/dense/sparse" \
    --align cameras --out "$ws/bench_eval_subject.json" > /dev/null 2>>"$ws.eval.log"
  /usr/bin/env python3 - "$ws/bench_eval.json" "$ws/bench_eval_subject.json" "$name" "$views" \
    "$seconds" <<'EOF'
import json, sys
path, subject_path, name, views, seconds = sys.argv[1:]
views = int(views)
report = json.load(open(path))
cameras, geometry = report["cameras"], report["geometry"]
refined = json.load(open(subject_path))["cameras"]
rotation_floor, accuracy_floor = (0.1, 0.15) if views >= 24 else (0.2, 0.3)
rotation, accuracy = cameras["rotation_median_deg"], geometry["accuracy_median_mm"]
on_face = refined["rotation_median_deg"]
recall = geometry["recall_1mm"]
checks = [cameras["matched"] == views, rotation <= rotation_floor, on_face <= rotation_floor,
          accuracy <= accuracy_floor, recall >= 0.85]
print(f"{name}, {views} views: {cameras['matched']}/{views} registered, rotation median "
      f"{rotation:.3f} deg against the room, {on_face:.3f} refined against the moving subject "
      f"(floor {rotation_floor}), fused accuracy median {accuracy:.3f} mm "
      f"(floor {accuracy_floor}), recall at 1 mm {recall:.3f} (floor 0.85); run {float(seconds):.0f} s; "
      f"{'meets the floors' if all(checks) else 'BELOW a floor'}", flush=True)
EOF
done
