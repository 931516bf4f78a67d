#!/usr/bin/env bash
# Builds the libFuzzer targets in their own clang tree and runs each one over its seed
# corpus, then replays every saved crash input.  Fails on any crash, sanitizer report,
# disallowed exception or broken invariant.  (The CTest test `fuzz` runs this.)
#
#   bash tests/fuzz/run-fuzz.sh [--src DIR] [--build DIR] [--seconds N] [--jobs N]
#                               [--keep-corpus] [TARGET...]
#
#   --src DIR      source tree (default: this script's repository)
#   --build DIR    clang build tree (default: SRC/build-fuzz)
#   --seconds N    -max_total_time of each target (default 8)
#   --jobs N       build parallelism (default 2)
#   --keep-corpus  grow BUILD/corpus/<target> across runs instead of starting from the
#                  seeds each time (for long runs)
#   TARGET...      a subset of: fuzz_codec fuzz_cannelloni fuzz_candump fuzz_csv_record
#                  fuzz_config (default: all)
#
# New inputs go to BUILD/corpus/<target>/ (the seeds in tests/fuzz/corpus/ are read
# only); a crash is saved as BUILD/artifacts/<target>/crash-* (copy it to
# tests/fuzz/regressions/<target>/ once fixed).  Prints one summary line per target:
#   fuzz: fuzz_codec: 123456 execs in 8 s (15432/s), corpus 41 -> 97, ok
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
src=$(cd "$here/../.." && pwd)
build=""
seconds=8
jobs=2
keep=0
targets=()
all=(fuzz_codec fuzz_cannelloni fuzz_candump fuzz_csv_record fuzz_config)
while [[ $# -gt 0 ]]; do
  case "$1" in
    --src) src=$(cd "$2" && pwd); shift 2 ;;
    --build) build=$2; shift 2 ;;
    --seconds) seconds=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --keep-corpus) keep=1; shift ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    fuzz_*) targets+=("$1"); shift ;;
    *) echo "run-fuzz: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[[ ${#targets[@]} -eq 0 ]] && targets=("${all[@]}")
[[ -n "$build" ]] || build="$src/build-fuzz"
fuzzdir="$src/tests/fuzz"

cxx=$(command -v clang++ || true)
if [[ -z "$cxx" ]]; then
  echo "run-fuzz: clang++ not found (bash tools/install-deps.sh installs clang and libclang-rt-14-dev)" >&2
  exit 1
fi

start=$(date +%s)
echo "run-fuzz: configuring $build (clang, -DGYRO_FUZZ=ON)"
mkdir -p "$build"
cmake -S "$src" -B "$build" -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DGYRO_FUZZ=ON >"$build/configure.log" 2>&1 || { cat "$build/configure.log" >&2; exit 1; }
echo "run-fuzz: building ${targets[*]} (-j$jobs)"
if ! cmake --build "$build" -j"$jobs" --target "${targets[@]}" >"$build/build.log" 2>&1; then
  tail -n 60 "$build/build.log" >&2
  echo "run-fuzz: build failed (full log: $build/build.log)" >&2
  exit 1
fi
built=$(date +%s)
echo "run-fuzz: built in $((built - start)) s"

# Sanitizer reports abort the run and print a stack; leaks are findings too.
export ASAN_OPTIONS="halt_on_error=1:detect_leaks=1:print_stacktrace=1:abort_on_error=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"

failed=()
for t in "${targets[@]}"; do
  exe="$build/bin/$t"
  seeds="$fuzzdir/corpus/$t"
  work="$build/corpus/$t"
  art="$build/artifacts/$t"
  log="$build/logs/$t.log"
  mkdir -p "$art" "$(dirname "$log")"
  [[ $keep -eq 1 ]] || rm -rf "$work"
  mkdir -p "$work"
  dict=()
  case "$t" in
    fuzz_config) dict=(-dict="$fuzzdir/config.dict") ;;
    fuzz_csv_record) dict=(-dict="$fuzzdir/csv.dict") ;;
    fuzz_candump) dict=(-dict="$fuzzdir/candump.dict") ;;
  esac
  n_seeds=$(find "$seeds" -type f | wc -l)
  status=ok
  # 1. Every saved crash input, replayed (libFuzzer runs files given as arguments once).
  reg="$fuzzdir/regressions/$t"
  if [[ -d "$reg" ]] && [[ -n "$(find "$reg" -type f)" ]]; then
    mapfile -t files < <(find "$reg" -type f | sort)
    if ! "$exe" "${files[@]}" >"$build/logs/$t.regressions.log" 2>&1; then
      status="REGRESSION FAILED (see $build/logs/$t.regressions.log)"
      tail -n 40 "$build/logs/$t.regressions.log" >&2
    else
      echo "run-fuzz: $t: ${#files[@]} regression inputs replayed, ok"
    fi
  fi
  # 2. The fuzzing run over the seeds.
  if ! "$exe" -max_total_time="$seconds" -timeout=20 -rss_limit_mb=2048 -max_len=8192 \
      -print_final_stats=1 -artifact_prefix="$art/" "${dict[@]}" "$work" "$seeds" \
      >"$log" 2>&1; then
    status="CRASH (see $log; input saved in $art/)"
    grep -E 'ERROR: |runtime error|invariant failed|uncaught exception|Test unit written' "$log" >&2 || tail -n 40 "$log" >&2
  fi
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
  n_work=$(find "$work" -type f | wc -l)
  secs=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -n 1)
  rate=""
  [[ -n "$execs" && -n "$secs" && "$secs" -gt 0 ]] && rate=" ($((execs / secs))/s)"
  echo "fuzz: $t: ${execs:-?} execs in ${secs:-?} s$rate, corpus $n_seeds seeds -> $n_work new, $status"
  [[ "$status" == ok ]] || failed+=("$t")
done

echo "run-fuzz: total $(( $(date +%s) - start )) s"
if [[ ${#failed[@]} -ne 0 ]]; then
  echo "run-fuzz: FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "run-fuzz: all targets ok"
