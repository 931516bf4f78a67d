#!/usr/bin/env bash
# run-cyclictest.sh: wake-up latency of this machine by Debian's cyclictest (rt-tests),
# as JSON, to stand beside the runner's realtime-mode figures.
#
# Usage: run-cyclictest.sh [-i PERIOD_US] [-d DURATION_S] [-H HIST_US] [-o FILE]
#                          [-P PRIO] [--no-rt]
#   -i PERIOD_US   timer period in microseconds (default 1000)
#   -d DURATION_S  how long to run, seconds (default 10; loops = duration / period)
#   -H HIST_US     histogram range in microseconds, 1 us buckets (default 1000)
#   -o FILE        also write the JSON to FILE
#   -P PRIO        SCHED_FIFO priority to ask for (default 80)
#   --no-rt        do not ask for SCHED_FIFO nor mlockall
#
# Runs `cyclictest -q -m -p PRIO -i PERIOD -l LOOPS -h HIST` (one thread; -n is added
# for rt-tests older than 2.0, where clock_nanosleep was not the default).  Where the
# machine does not permit SCHED_FIFO (-p) or mlockall (-m), it retries without them and
# says so in the JSON ("rt_priority": null, "mlockall": false).  Prints one line:
#   {"tool": "cyclictest", "version": "2.40", "period_us": 1000, "loops": 10000,
#    "duration_s": 10, "rt_priority": 80, "mlockall": true, "samples": 10000,
#    "histogram_max_us": 1000, "overflows": 0,
#    "latency_us": {"min": .., "avg": .., "p50": .., "p99": .., "max": ..}}
# min, avg and max are cyclictest's own (avg from its --json file where it has one,
# else from the histogram, else its whole-us summary); p50 and p99 are the nearest-rank
# percentiles from the histogram, counting overflows as beyond its range ("p99_overflow":
# true and p99 = max when the 99th percentile itself is beyond it: rerun with a larger
# -H; p50 likewise).  A histogram bin k holds latencies in [k, k+1) us, so these are
# the lower edges: gyro-rt's and gyro-emulator's LatencyStats report the upper edge, 1 us
# more.  rt-tests 2.x will not start at all where the process may not use SCHED_FIFO
# (not root, no CAP_SYS_NICE, RLIMIT_RTPRIO 0; the soft limits are raised to the hard
# ones first): then it prints {"tool": "cyclictest", ..., "error": "..",
# "latency_us": null} and exits 3.
# Exit status 0; 1 if the measurement run failed; 2 on bad arguments or no cyclictest;
# 3 if cyclictest is not permitted to run here.
set -euo pipefail

period=1000 duration=10 hist=1000 out="" prio=80 rt=1
usage() { sed -n '2,/^[^#]/{/^#/s/^# \{0,1\}//p}' "$0"; }
die() { echo "run-cyclictest.sh: error: $*" >&2; exit 2; }
is_uint() { [[ $1 =~ ^[0-9]+$ ]] && (( 10#$1 > 0 )); }
while (( $# )); do
    case $1 in
        -i) is_uint "${2:-}" || die "-i wants a period in us"; period=$((10#$2)); shift 2 ;;
        -d) [[ ${2:-} =~ ^[0-9]+(\.[0-9]+)?$ ]] || die "-d wants seconds"; duration=$2
            shift 2 ;;
        -H) is_uint "${2:-}" || die "-H wants microseconds"; hist=$((10#$2)); shift 2 ;;
        -o) [[ -n ${2:-} ]] || die "-o wants a file"; out=$2; shift 2 ;;
        -P) if ! is_uint "${2:-}" || (( 10#$2 > 99 )); then die "-P wants 1..99"; fi
            prio=$((10#$2)); shift 2 ;;
        --no-rt) rt=0; shift ;;
        -h|--help) usage; exit 0 ;;
        *) usage >&2; exit 2 ;;
    esac
done
command -v cyclictest >/dev/null 2>&1 || die "cyclictest not found (apt-get install rt-tests)"

loops=$(awk -v d="$duration" -v p="$period" 'BEGIN { n = int(d * 1e6 / p + 0.5); print (n < 1 ? 1 : n) }')
help=$(cyclictest --help 2>&1 || true)
version=$(sed -n 's/^cyclictest V *\([0-9.]*\).*/\1/p' <<<"$help" | head -1)
base=(-q -i "$period" -h "$hist")
grep -qE '^ *-n ' <<<"$help" && base+=(-n)

# Use what the limits grant an unprivileged user (limits.conf rtprio / memlock).
ulimit -Sr "$(ulimit -Hr)" 2>/dev/null || true
ulimit -Sl "$(ulimit -Hl)" 2>/dev/null || true
# Probe which of -p / -m the machine permits (a few loops each).
attempts=()
(( rt )) && attempts+=("-m -p $prio" "-m" "-p $prio")
attempts+=("")
chosen="" found=0 why=""
for extra in "${attempts[@]}"; do
    # shellcheck disable=SC2086
    if why=$(cyclictest "${base[@]}" $extra -l 3 2>&1 >/dev/null); then
        chosen=$extra found=1
        break
    fi
done
if (( !found )); then
    # rt-tests >= 2.0 refuses to run at all unless the process may switch to SCHED_FIFO
    # (check_privs), even for a SCHED_OTHER measurement: nothing to fall back to.
    # shellcheck disable=SC1003  # a backslash inside single quotes, meant
    why=$(tr '\n"\\' '   ' <<<"$why" | sed 's/  */ /g; s/ $//')
    echo "run-cyclictest.sh: cyclictest does not run here: $why" >&2
    json="{\"tool\": \"cyclictest\", \"version\": \"$version\", \"period_us\": $period, \"error\": \"$why\", \"latency_us\": null}"
    echo "$json"
    [[ -n $out ]] && echo "$json" >"$out"
    exit 3
fi
[[ $chosen == *-p* ]] && rt_prio=$prio || rt_prio=null
[[ $chosen == *-m* ]] && mlock=true || mlock=false
if (( rt )) && [[ $rt_prio == null ]]; then
    echo "run-cyclictest.sh: SCHED_FIFO not permitted here: running without -p" >&2
fi

tmp=$(mktemp)
jsonopt=()
grep -q -- '--json' <<<"$help" && jsonopt=(--json="$tmp.json")
trap 'rm -f "$tmp" "$tmp.err" "$tmp.json"' EXIT
# shellcheck disable=SC2086  # $chosen is zero to three words on purpose
if ! cyclictest "${base[@]}" $chosen -l "$loops" "${jsonopt[@]}" >"$tmp" 2>"$tmp.err"; then
    cat "$tmp.err" >&2; exit 1
fi
# rt-tests >= 2.0 writes the exact average (the histogram summary has it in whole us).
exact_avg=""
[[ -s $tmp.json ]] && exact_avg=$(sed -n 's/^ *"avg": *\([0-9.][0-9.]*\).*/\1/p' "$tmp.json" | head -1)

json=$(awk -v period="$period" -v loops="$loops" -v dur="$duration" -v prio="$rt_prio" \
          -v mlock="$mlock" -v hist="$hist" -v ver="$version" -v exact="$exact_avg" '
    /^[0-9]+ +[0-9]+/ { us = $1 + 0; c = $2 + 0; n[us] = c; total += c; sum += us * c
                        if (us > top) top = us; next }
    /^# Min Latencies:/ { mn = $4 + 0 }
    /^# Avg Latencies:/ { av = $4 + 0 }
    /^# Max Latencies:/ { mx = $4 + 0 }
    /^# Histogram Overflows:/ { ov = $4 + 0 }
    END {
        samples = total + ov
        if (samples == 0) { print "no samples" > "/dev/stderr"; exit 1 }
        p50 = pct(0.50, samples, top); p99 = pct(0.99, samples, top)
        p99_over = "false"
        if (p50 < 0) p50 = mx
        if (p99 < 0) { p99 = mx; p99_over = "true" }
        avg = (exact != "") ? exact + 0 : (ov == 0) ? sum / total : av
        printf "{\"tool\": \"cyclictest\", \"version\": \"%s\", \"period_us\": %d, " \
               "\"loops\": %d, \"duration_s\": %s, \"rt_priority\": %s, \"mlockall\": %s, " \
               "\"samples\": %d, \"histogram_max_us\": %d, \"overflows\": %d, " \
               "\"p99_overflow\": %s, " \
               "\"latency_us\": {\"min\": %d, \"avg\": %.2f, \"p50\": %d, \"p99\": %d, \"max\": %d}}\n",
               ver, period, loops, dur, prio, mlock, samples, hist, ov, p99_over,
               mn, avg, p50, p99, mx
    }
    # The nearest-rank percentile q of the histogram (-1: beyond its range).
    function pct(q, samples, top,   rank, acc, us) {
        rank = int(q * samples); if (rank < q * samples) rank++
        if (rank < 1) rank = 1
        acc = 0
        for (us = 0; us <= top; us++) { acc += n[us]; if (acc >= rank) return us }
        return -1
    }' "$tmp")
echo "$json"
[[ -n $out ]] && echo "$json" >"$out"
exit 0
