#!/usr/bin/env bash
# Bounded fuzzing of every target (the CI step, and by hand for longer runs).
#
#   tests/fuzz/run.sh [CPP_RUNS] [PY_RUNS] [SECONDS_PER_TARGET]
#
# Builds the libFuzzer targets (clang, -DSPARSEMOCAP_FUZZ=ON) in build/fuzz,
# writes the seed corpus from synthetic mocap (make_seeds.py), then runs each
# C++ target for CPP_RUNS inputs (default 20000) and each atheris target for
# PY_RUNS inputs (default 5000), each stopped after SECONDS_PER_TARGET
# (default 40) at the latest. Any crash, sanitizer report, undocumented
# exception, timeout (hang) or excess memory fails the script; the input is
# kept in $FUZZ_ARTIFACTS (default build/fuzz/artifacts) for a regression
# test. Needs clang, libclang-rt-*-dev and the Python package with atheris.
set -euo pipefail
cd "$(dirname "$0")/../.."
CPP_RUNS=${1:-20000}
PY_RUNS=${2:-5000}
SECONDS_PER_TARGET=${3:-40}
PY=${PYTHON:-python3}
BUILD=${FUZZ_BUILD_DIR:-build/fuzz}
ARTIFACTS=${FUZZ_ARTIFACTS:-$BUILD/artifacts}

CC=clang CXX=clang++ cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DSPARSEMOCAP_ALLOW_DOWNLOADS=OFF -DSPARSEMOCAP_FUZZ=ON -DSPARSEMOCAP_BUILD_TESTS=OFF \
  -DSPARSEMOCAP_BUILD_EXAMPLES=OFF -DSPARSEMOCAP_INSTALL=OFF >/dev/null
cmake --build "$BUILD" -j2 --target fuzz_json fuzz_npy_header fuzz_database

WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$PY" tests/fuzz/make_seeds.py "$WORK/seeds"
mkdir -p "$ARTIFACTS"

# -timeout: a single input running longer is a hang; -rss_limit_mb: memory.
COMMON=(-timeout=20 -rss_limit_mb=2048 -max_total_time="$SECONDS_PER_TARGET" -print_final_stats=1)
status=0
run_target() {  # name, command...
  local name=$1; shift
  local corpus="$WORK/corpus/$name"
  mkdir -p "$corpus"
  echo "--- fuzz $name"
  if ! "$@" "${COMMON[@]}" -artifact_prefix="$ARTIFACTS/$name-" "$corpus" "$WORK/seeds/$name" \
      >"$WORK/$name.log" 2>&1; then
    tail -n 40 "$WORK/$name.log"
    echo "FAIL: fuzz target $name found a problem (input in $ARTIFACTS)"
    status=1
  fi
  grep -E "stat::number_of_executed_units|Done [0-9]+ runs" "$WORK/$name.log" | tail -n 2 || true
}

export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for t in json npy_header database; do
  run_target "$t" "$BUILD/tests/fuzz/fuzz_$t" -runs="$CPP_RUNS"
done
for t in asf amc bvh recording; do
  run_target "$t" "$PY" tests/fuzz/fuzz_python.py "$t" -runs="$PY_RUNS"
done
exit $status
