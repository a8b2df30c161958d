#!/usr/bin/env bash
# Builds facemvs with AddressSanitizer + UndefinedBehaviorSanitizer into build-asan/ and runs
# the default (not `slow`) tests under them. Any sanitizer report fails the run.
# usage: scripts/sanitize.sh [extra ctest arguments]
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFACEMVS_SANITIZE=ON \
  -DFACEMVS_BUILD_BENCHMARKS=OFF > build-asan.log 2>&1 || { tail -30 build-asan.log; exit 1; }
start=$(date +%s)
cmake --build build-asan -j"$(nproc)" >> build-asan.log 2>&1 || { tail -30 build-asan.log; exit 1; }
built=$(date +%s)
# Leaks are not checked: Mesa, Embree and COLMAP's runtime keep process-lifetime allocations.
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:halt_on_error=1
export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
ctest --test-dir build-asan -LE slow --output-on-failure "$@"
echo "sanitize: build $((built - start)) s, tests $(( $(date +%s) - built )) s"
