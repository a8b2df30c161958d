#!/usr/bin/env bash
# Runs facemvs on every capture folder given and prints one line per capture; a failed
# capture is reported and the others go on. Usage: scripts/batch.sh OUT CAPTURE...
set -u
if [ "$#" -lt 2 ]; then
  echo "usage: scripts/batch.sh OUT_DIR CAPTURE_DIR..." >&2
  exit 2
fi
out=$1
shift
facemvs=${FACEMVS:-$(dirname "$0")/../build/facemvs}
mkdir -p "$out"
echo "capture,status,seconds" > "$out/summary.csv"
failed=0
for capture in "$@"; do
  name=$(basename "$capture")
  images=$capture
  [ -d "$capture/images" ] && images=$capture/images
  start=$(date +%s)
  if "$facemvs" run "$images" --workspace "$out/$name" > "$out/$name.log" 2>&1; then
    status=ok
  else
    status=failed
    failed=$((failed + 1))
    echo "$name: $(tail -n 1 "$out/$name.log")" >&2
  fi
  echo "$name,$status,$(( $(date +%s) - start ))" >> "$out/summary.csv"
done
echo "batch: $# captures, $failed failed -> $out/summary.csv"
