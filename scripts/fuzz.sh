#!/usr/bin/env bash
# Fuzzes every reader of outside files with libFuzzer (clang from Debian) for a bounded time.
# usage: scripts/fuzz.sh [SECONDS_PER_TARGET=60]
# Crashes are saved under build-fuzz/crashes/TARGET/; copy each into
# tests/fuzz/corpus/TARGET/ once fixed, where the normal build replays it (ctest -R fuzz/).
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
if ! command -v clang++-14 > /dev/null; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    clang-14 libclang-rt-14-dev libomp-14-dev
fi
targets=(colmap_text colmap_binary transforms ply obj image dense exif)
# OSS-Fuzz's flags (-O1, line tables only): builds about twice as fast as -O2 -g and still
# names the file and line of every frame in a crash's stack.
generator=()
if command -v ninja > /dev/null && [ ! -f build-fuzz/Makefile ]; then generator=(-G Ninja); fi
cmake -S . -B build-fuzz "${generator[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only -DNDEBUG" \
  -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -gline-tables-only -DNDEBUG" -DCMAKE_C_COMPILER=clang-14 \
  -DCMAKE_CXX_COMPILER=clang++-14 -DFACEMVS_FUZZ=ON -DFACEMVS_NATIVE=OFF \
  -DFACEMVS_BUILD_BENCHMARKS=OFF > build-fuzz.log 2>&1 \
  || { tail -30 build-fuzz.log; exit 1; }
cmake --build build-fuzz -j"$(nproc)" --target "${targets[@]/#/fuzz_}" >> build-fuzz.log 2>&1 \
  || { tail -30 build-fuzz.log; exit 1; }
status=0
for t in "${targets[@]}"; do
  corpus=build-fuzz/corpus/$t crashes=build-fuzz/crashes/$t
  mkdir -p "$corpus" "$crashes"
  cp -n tests/fuzz/corpus/"$t"/* "$corpus"/ 2>/dev/null || true
  if build-fuzz/tests/fuzz_"$t" "$corpus" -max_total_time="$seconds" -rss_limit_mb=4096 \
       -max_len=65536 -artifact_prefix="$crashes/" -print_final_stats=1 > "build-fuzz/$t.log" 2>&1; then
    echo "fuzz $t: $(grep -o 'stat::number_of_executed_units: *[0-9]*' build-fuzz/$t.log | grep -o '[0-9]*$') runs in ${seconds} s, no crash"
  else
    echo "fuzz $t: CRASH, see build-fuzz/$t.log and $crashes/"; tail -20 "build-fuzz/$t.log"; status=1
  fi
done
exit $status
