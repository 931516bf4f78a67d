#!/usr/bin/env bash
# Benchmarks: builds a Release tree (build-bench), runs gyro-bench (console on stderr, JSON to
# out/bench/gyro-bench.json), runs the scipy solve_ivp peer on the same 10 ms case-(d)
# computation (out/bench/peer.json), and prints a table on stdout: each benchmark's time,
# the peer ratios, and the agreement of the C++ and Python final states.  Both sides are
# measured in this one run.  It fails (exit 1, "BELOW TARGET" on stdout) when the offline
# simulator's one-shot is less than MIN_RATIO (default 100) times faster than the peer,
# or when the final states disagree.
# Extra arguments go to gyro-bench (e.g. --benchmark_repetitions=5).
# Env: BUILD_DIR (default <repo>/build-bench), OUT_DIR (default <repo>/out/bench),
#      PYTHON (default /usr/bin/python3: Debian's numpy/scipy), JOBS (default 2).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BUILD_DIR="${BUILD_DIR:-$ROOT/build-bench}"
OUT_DIR="${OUT_DIR:-$ROOT/out/bench}"
PYTHON="${PYTHON:-/usr/bin/python3}"
JOBS="${JOBS:-2}"
MIN_RATIO="${MIN_RATIO:-100}"
log() { echo "run-bench: $*" >&2; }

if ! grep -Eq '^[[:space:]]*add_subdirectory\([[:space:]]*bench[[:space:]]*\)' "$ROOT/tests/CMakeLists.txt"; then
  log "tests/CMakeLists.txt has no add_subdirectory(bench): gyro-bench would not be built"
  exit 2
fi

log "configuring $BUILD_DIR (Release)"
cmake -S "$ROOT" -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release >&2
log "building gyro-bench"
cmake --build "$BUILD_DIR" --target gyro-bench -j"$JOBS" >&2

mkdir -p "$OUT_DIR"
BENCH_JSON="$OUT_DIR/gyro-bench.json"
PEER_JSON="$OUT_DIR/peer.json"

log "running gyro-bench (console below, JSON -> $BENCH_JSON)"
"$BUILD_DIR/bin/gyro-bench" --benchmark_format=console \
  --benchmark_out="$BENCH_JSON" --benchmark_out_format=json "$@" >&2

# The peer gets the exact case-(d) voltages gyro-bench used (from its JSON context).
read -r VDC VXX VYY VQ RATE T < <("$PYTHON" - "$BENCH_JSON" <<'EOF'
import json, sys
c = json.load(open(sys.argv[1]))["context"]
print(*(c["case_d_" + k] for k in ("V_DC", "v_xx", "v_yy", "v_q", "rate_rad_per_s", "T_s")))
EOF
)
log "running the solve_ivp peer (DOP853, best of 3; V_DC = $VDC V)"
"$PYTHON" "$ROOT/tools/bench/peer_solve_ivp.py" --vdc "$VDC" --vxx "$VXX" --vyy "$VYY" --vq "$VQ" \
  --rate "$RATE" --T "$T" --repeat 3 >"$PEER_JSON"

BUILD_TYPE="$(sed -n 's/^CMAKE_BUILD_TYPE:[A-Z]*=//p' "$BUILD_DIR/CMakeCache.txt")"
"$PYTHON" - "$BENCH_JSON" "$PEER_JSON" "$BUILD_TYPE" "$MIN_RATIO" <<'EOF'
import json, math, sys
bench = json.load(open(sys.argv[1]))
peer = json.load(open(sys.argv[2]))
build_type = sys.argv[3]
min_ratio = float(sys.argv[4])
ctx = bench["context"]
scale = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}
rows = {}
for b in bench["benchmarks"]:
    if b.get("run_type", "iteration") == "aggregate" and b.get("aggregate_name") != "median":
        continue
    name = b.get("run_name", b["name"])
    rows[name] = b  # with repetitions: the median aggregate wins (it comes last)

def fmt_time(s):
    for unit, f in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if s >= f:
            return f"{s / f:10.3f} {unit}"
    return f"{s / 1e-9:10.3f} ns"

# (Debian's libbenchmark reports itself as a debug build; that is the library, not our code.)
print(f"gyro-bench ({build_type} build, {ctx.get('num_cpus', '?')} CPUs @ "
      f"{ctx.get('mhz_per_cpu', '?')} MHz, load {(ctx.get('load_avg') or ['?'])[0]}; wall time per iteration)")
print(f"  {'benchmark':34s} {'time':>13s}  counters")
sec = {}
for name, b in rows.items():
    s = b["real_time"] * scale[b["time_unit"]]
    sec[name] = s
    skip = {"name", "run_name", "run_type", "repetitions", "repetition_index", "threads",
            "iterations", "real_time", "cpu_time", "time_unit", "family_index",
            "per_family_instance_index", "aggregate_name", "aggregate_unit", "error_occurred",
            "error_message"}
    counters = ", ".join(f"{k} {v:.6g}" for k, v in b.items() if k not in skip)
    err = f"  ERROR: {b['error_message']}" if b.get("error_occurred") else ""
    print(f"  {name:34s} {fmt_time(s)}  {counters}{err}")

print("\npeer: scipy solve_ivp DOP853, rtol 1e-11, atol 1e-13 (scaled state), t_eval at 1 MHz")
print(f"  {'solve_ivp 10 ms (best of 3)':34s} {fmt_time(peer['peer_s'])}  nfev {peer['nfev']}, "
      f"outputs {peer['outputs']}")
for name in ("BM_Integrate10msOneShot", "BM_Scenario10ms", "BM_Integrate10msOneShotRkf78"):
    if name in sec:
        print(f"  ratio peer / {name:28s} {peer['peer_s'] / sec[name]:10.1f} x")
if "BM_Integrate10msSingleAdvance" in sec:  # context: both sides at their natural step size
    print(f"  (context) peer / BM_Integrate10msSingleAdvance {peer['peer_s'] / sec['BM_Integrate10msSingleAdvance']:6.1f} x"
          "  (C++ without the 1 us output grid; solve_ivp interpolates t_eval)")

ok = True
target = "BM_Integrate10msOneShot"
if target in sec:
    ratio = peer["peer_s"] / sec[target]
    fast = ratio >= min_ratio
    print(f"\ntarget: {target} at least {min_ratio:g} x faster than solve_ivp: "
          f"{ratio:.1f} x ({sec[target] * 1e3:.3f} ms against {peer['peer_s'] * 1e3:.1f} ms) -> "
          f"{'MET' if fast else 'BELOW TARGET'}")
    if not fast:
        print(f"run-bench: {target} is only {ratio:.1f} x the peer (target {min_ratio:g} x); "
              "machine load moves the ratio: re-run with --benchmark_repetitions=3", file=sys.stderr)
    ok = fast
else:
    print(f"\ntarget: {target} did not run (filtered out?): no ratio to check")
if "case_d_x_end_m" in ctx:
    xc, yc = float(ctx["case_d_x_end_m"]), float(ctx["case_d_y_end_m"])
    xp, yp = peer["x_end_m"], peer["y_end_m"]
    rc = math.hypot(xc, yc)
    rel = math.hypot(xc - xp, yc - yp) / rc
    print("\nsame computation? final position at t = 10 ms")
    print(f"  C++ (one-shot)  x = {xc:+.12e} m, y = {yc:+.12e} m")
    print(f"  Python (peer)   x = {xp:+.12e} m, y = {yp:+.12e} m")
    print(f"  |dq| / |q|      {rel:.3e}")
    if "case_d_scenario_x_end_m" in ctx:
        xs, ys = float(ctx["case_d_scenario_x_end_m"]), float(ctx["case_d_scenario_y_end_m"])
        print(f"  scenario vs one-shot |dq| / |q| {math.hypot(xs - xc, ys - yc) / rc:.3e}")
    agree = rel < 1e-6
    if "case_d_rkf78_x_end_m" in ctx:
        xr, yr = float(ctx["case_d_rkf78_x_end_m"]), float(ctx["case_d_rkf78_y_end_m"])
        dr = math.hypot(xc - xr, yc - yr)
        print(f"  C++ RKF78       x = {xr:+.12e} m, y = {yr:+.12e} m")
        print(f"  one-shot vs RKF78 |dq| = {dr:.3e} m (threshold 1e-12 m)")
        agree = agree and dr < 1e-12
    print(f"  {'agree' if agree else 'DISAGREE'} (peer threshold 1e-6 relative)")
    ok = ok and agree
sys.exit(0 if ok else 1)
EOF
