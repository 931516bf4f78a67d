#!/usr/bin/env bash
# vcan tier check: the tools/diag scripts (candump/cansend) driving a live gyro-emulator
# and gyro-rt pair on IFACE (vcan0), both started by hand from a socketcan configuration,
# the runner WITHOUT --start: nothing happens until the scripts say so.
#
#   diag-live.sh GYRO_EMULATOR GYRO_RT SOURCE_DIR [IFACE]
#
# Steps, each bounded by a timeout (a stuck step fails the check, never hangs the tier):
#   watch-state.sh and read-params.sh watch from the start; the runner's Status says IDLE
#   and stays there; start-calibration.sh; watch-state.sh sees CALIBRATE, then OPERATE
#   (auto_operate is on by default), never FAULT; read-params.sh prints the identified
#   parameters: the first identification within 0.05 % / 0.05 deg of the emulator's
#   truth, the verifying one (after the trim) with h/k_n near zero; read-angle.sh prints
#   angles; record.sh records the bus around stop.sh; stop.sh makes the runner and the
#   emulator exit 0; record.sh ends on the silence after them (-T), and decode.sh decodes
#   its log with zero CRC failures and shows the Stop command.
# The pair runs lockstep (as fast as the two CPUs allow) under nice(1), so that the
# scripts (python3 and candump) stay responsive under emulation.
# Logs in $GYRO_VCAN_OUTDIR/diag-live/.
set -uo pipefail
emu_bin=$1 rt_bin=$2 src=$3 iface=${4:-vcan0}
diag=$src/tools/diag
out=${GYRO_VCAN_OUTDIR:-/tmp}/diag-live
rm -rf "$out"
mkdir -p "$out"
export GYRO_DIAG_STATE=$out PYTHON=/usr/bin/python3
vcan_name=diag-live
fail_logs=(watch-state.txt read-params.txt read-angle.txt runner.out emulator.out record.err)
# shellcheck source=lib.sh
. "$src/tests/vcan/lib.sh"
# The candump inside a diag script (its child) has bound its socket.
script_bound() {
  local c
  for c in $(pgrep -P "$1" 2>/dev/null) $(pgrep -P "$(pgrep -P "$1" | paste -sd, -)" 2>/dev/null); do
    [[ $(cat "/proc/$c/comm" 2>/dev/null) == candump ]] && bound "$c" && return 0
  done
  return 1
}

# The demo's configuration on SocketCAN (IDs and scalings as the scripts read them).
cfg=$out/diag-run.toml
socketcan_config "$cfg"
export GYRO_CONFIG=$cfg

# Watchers (IdentifiedParams is sent once per identification, so read-params.sh must
# listen before the calibration starts) and the pair, all at once.  Each watcher runs
# under timeout(1), which also signals its whole process group on the cleanup's TERM.
timeout -k 2 90 "$diag/watch-state.sh" "$iface" > "$out/watch-state.txt" 2>&1 &
ws=$!; pids+=("$ws")
timeout -k 2 90 "$diag/read-params.sh" -n 2 "$iface" > "$out/read-params.txt" 2>&1 &
rp=$!; pids+=("$rp")
nice -n 10 "$emu_bin" --config "$cfg" --stats-json "$out/emulator.json" > "$out/emulator.out" 2>&1 &
emu=$!; pids+=("$emu")
nice -n 10 "$rt_bin" --config "$cfg" --json "$out/runner.json" > "$out/runner.out" 2>&1 &
rt=$!; pids+=("$rt")
for p in "$ws" "$rp"; do wait_for 60 script_bound "$p" || fail "a diag script's candump did not start"; done
say "watch-state.sh, read-params.sh listening"
wait_for 30 grep -q 'state=IDLE' "$out/watch-state.txt" || fail "no IDLE Status from the runner"
say "watch-state.sh: $(grep -m1 'state=' "$out/watch-state.txt")"
gone "$rt" && fail "gyro-rt exited early"
grep -q 'state=CALIBRATE' "$out/watch-state.txt" && fail "the runner calibrates without a command"

"$diag/start-calibration.sh" "$iface" 2> "$out/start-calibration.err" ||
  fail "start-calibration.sh: $(cat "$out/start-calibration.err")"
say "start-calibration.sh: $(cat "$out/start-calibration.err")"
wait_for 30 grep -q 'state=CALIBRATE' "$out/watch-state.txt" || fail "watch-state.sh saw no CALIBRATE"
say "watch-state.sh: CALIBRATE"
wait_for 60 grep -q 'state=OPERATE' "$out/watch-state.txt" || fail "watch-state.sh saw no OPERATE"
say "watch-state.sh: OPERATE"
grep -q 'state=FAULT' "$out/watch-state.txt" && fail "the runner went to FAULT"

wait_for 20 gone "$rp" || fail "read-params.sh did not get 2 IdentifiedParams frames"
wait "$rp"; rc=$?
[[ $rc -eq 0 ]] || fail "read-params.sh exit $rc"
say "read-params.sh:"; sed 's/^/    /' "$out/read-params.txt"
/usr/bin/python3 - "$out/read-params.txt" "$cfg" <<'EOF' || fail "read-params.sh output"
import re, sys, tomllib
lines = [l.strip() for l in open(sys.argv[1]) if "IdentifiedParams" in l]
dev = tomllib.load(open(sys.argv[2], "rb"))["device"]
if len(lines) != 2:
    print(f"{len(lines)} IdentifiedParams lines, want 2"); sys.exit(1)
first, verify = (dict(re.findall(r"(\w+)=(\S+)", l)) for l in lines)
h, a = float(first["h_rel_pct"]), float(first["alpha_deg"])
if first["valid"] != "1" or first["verified"] != "0" or abs(h - 100 * dev["h_rel"]) > 0.05 \
        or abs(a - dev["alpha_deg"]) > 0.05:
    print(f"identification not the truth (h/kn {100 * dev['h_rel']} %, alpha {dev['alpha_deg']} deg): {lines[0]}")
    sys.exit(1)
if verify["valid"] != "1" or verify["verified"] != "1" or abs(float(verify["h_rel_pct"])) > 0.2:
    print(f"verifying identification: want verified=1 and |h/kn| < 0.2 % after the trim: {lines[1]}")
    sys.exit(1)
print(f"identified h/kn {h:.4f} % (truth {100 * dev['h_rel']:.4f}), alpha {a:.4f} deg (truth {dev['alpha_deg']:.4f}); "
      f"after the trim h/kn {float(verify['h_rel_pct']):.4f} %")
EOF

timeout -k 2 30 "$diag/read-angle.sh" -n 5 -T 5000 "$iface" > "$out/read-angle.txt" 2>&1 || fail "read-angle.sh exit $?"
n=$(grep -c 'AngleOutput.*phi_deg=' "$out/read-angle.txt")
say "read-angle.sh: $n line(s), last: $(tail -n 1 "$out/read-angle.txt")"
[[ $n -ge 1 ]] || fail "read-angle.sh printed no angle"

# record.sh around the stop: it ends by itself after 1.5 s without a frame (-T).  The
# whole run would be tens of thousands of frames, slow to decode under emulation.  It
# writes to /tmp (tmpfs in the VM): candump writing onto the 9p share falls behind the
# lockstep pair and its socket queue overflows, losing frames (the Stop among them).
tmplog=$(mktemp /tmp/diag-live.XXXXXX.log)
timeout -k 2 30 "$diag/record.sh" -T 1500 "$tmplog" "$iface" 2> "$out/record.err" &
rec=$!; pids+=("$rec")
wait_for 20 script_bound "$rec" || fail "record.sh's candump did not start"
sleep 0.3
"$diag/stop.sh" "$iface" 2> "$out/stop.err" || fail "stop.sh: $(cat "$out/stop.err")"
say "stop.sh: $(cat "$out/stop.err")"
wait_for 20 gone "$rt" || fail "the runner did not exit on stop.sh"
wait "$rt"; rc=$?
[[ $rc -eq 0 ]] || fail "gyro-rt exit $rc after stop.sh"
wait_for 20 gone "$emu" || fail "the emulator did not exit on stop.sh"
wait "$emu"; rc=$?
[[ $rc -eq 0 ]] || fail "gyro-emulator exit $rc after stop.sh"
say "gyro-rt and gyro-emulator exited 0; runner states: $(/usr/bin/python3 -c 'import json,sys; print(" ".join(json.load(open(sys.argv[1]))["states"]))' "$out/runner.json")"
wait_for 20 gone "$rec" || fail "record.sh did not end after the bus went quiet"
wait "$rec"; rc=$?
say "record.sh (exit $rc): $(grep -v recording "$out/record.err" | tr '\n' ' ')"
mv "$tmplog" "$out/diag.log" 2>/dev/null || cp "$tmplog" "$out/diag.log"
[[ $rc -eq 0 ]] || fail "record.sh exit $rc"
kill -TERM "$ws" 2>/dev/null

"$diag/decode.sh" "$out/diag.log" --only Command,Status --json "$out/diag.summary.json" > "$out/decode.txt" 2>&1 ||
  fail "decode.sh exit $?: $(tail -n 3 "$out/decode.txt")"
grep -v '^ ' "$out/decode.txt" | grep -v '^summary' | sed 's/^/    /'
/usr/bin/python3 - "$out/diag.summary.json" "$out/decode.txt" <<'EOF' || fail "decoded log"
import json, sys
s = json.load(open(sys.argv[1]))
text = open(sys.argv[2]).read()
bad = []
if s["frames"] < 10: bad.append(f"only {s['frames']} frames")
if s["crc_failures"] or s["bad_frames"] or s["unknown_ids"]: bad.append("bad frames in the log")
for k in ("Command", "Status", "CapacitanceSample", "DriveVoltages"):
    if s["counts"][k] == 0: bad.append(f"no {k} frame")
if "Command seq=" not in text or "code=Stop" not in text: bad.append("no Stop command decoded")
print(f"decode.sh: {s['frames']} frames, CRC failures {s['crc_failures']}, bad {s['bad_frames']}, "
      + ", ".join(f"{k} {v}" for k, v in s["counts"].items()))
if bad: print("; ".join(bad)); sys.exit(1)
EOF
say "PASS"
