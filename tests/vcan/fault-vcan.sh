#!/usr/bin/env bash
# vcan tier check: faults that are about SocketCAN itself, on a live gyro-emulator
# and gyro-rt pair on IFACE (vcan0), with candump -L recording the bus and cansend /
# cangen as the third node:
#   - a flood from a third node: 20000 frames of a foreign ID (0x7FF; both sockets filter
#     it in the kernel: never seen) and 200 classic 8-byte frames on the sample and drive
#     IDs (wrong length: counted by both, never used) while the pair calibrates;
#   - error frames: 3 CAN_ERR_PROT error frames (cansend 20000008#...) in OPERATE are
#     counted and change nothing; one CAN_ERR_BUSOFF (cansend 20000040#...) puts the
#     runner to FAULT with code 6 (bus-off), Safe drive frames at 0 V, latched until the
#     Rearm command; then Stop.
# Passes when the runner's Status frames show IDLE -> CALIBRATE -> ... -> OPERATE ->
# FAULT (code 6) -> IDLE, its JSON counts 4 error frames, 1 bus-off and the wrong-length
# frames, the emulator counts the same error frames, every drive frame in candump's log is
# within 20 V, and every one after the bus-off until the Rearm is Safe with 0 V.
#
#   fault-vcan.sh GYRO_EMULATOR GYRO_RT SOURCE_DIR [IFACE]
# Logs in $GYRO_VCAN_OUTDIR/fault-vcan/.
set -uo pipefail
emu_bin=$1 rt_bin=$2 src=$3 iface=${4:-vcan0}
out=${GYRO_VCAN_OUTDIR:-/tmp}/fault-vcan
rm -rf "$out"
mkdir -p "$out"
mk="/usr/bin/python3 $src/tests/vcan/mkframe.py"
vcan_name=fault-vcan
fail_logs=(runner.out emulator.out)
# shellcheck source=lib.sh
. "$src/tests/vcan/lib.sh"
# The runner's Status frames in candump -L: "200##F" then seq, state, fault (u16 LE).
status_seen() {  # STATE_HEX [FAULT_HEX4]
  grep -qE "^\([0-9.]+\) $iface 200##[0-9A-F][0-9A-F]{2}$1${2:-}" "$out/status.log"
}

cfg=$out/fault-run.toml
socketcan_config "$cfg"

# Recorders: Status frames only (small, to poll), and drives + error frames for the end.
# Both on /tmp (tmpfs in the VM): candump onto the 9p share falls behind the pair.
tmp=$(mktemp -d /tmp/fault-vcan.XXXXXX)
candump -L "$iface,200:7FF" > "$out/status.log" 2>&1 &
c1=$!; pids+=("$c1")
candump -L "$iface,110:7FF,#FFFFFFFF" > "$tmp/drives.log" 2>&1 &
c2=$!; pids+=("$c2")
wait_for 20 bound "$c1" && wait_for 20 bound "$c2" || fail "candump did not start"
nice -n 10 "$emu_bin" --config "$cfg" --stats-json "$out/emulator.json" > "$out/emulator.out" 2>&1 &
emu=$!; pids+=("$emu")
nice -n 10 "$rt_bin" --config "$cfg" --json "$out/runner.json" > "$out/runner.out" 2>&1 &
rt=$!; pids+=("$rt")
wait_for 30 status_seen 00 || fail "no IDLE Status from the runner"
say "runner IDLE"

cansend "$iface" "$($mk 1 1 0 0 0 0)" || fail "cansend StartCalibration"
wait_for 30 status_seen 01 || fail "no CALIBRATE"
say "CALIBRATE; flooding from a third node"
cangen "$iface" -g 0 -i -I 7FF -L 8 -D i -n 20000 2> "$out/cangen-7ff.err" || fail "cangen 7FF"
cangen "$iface" -g 1 -i -I 120 -L 8 -n 100 2> "$out/cangen-120.err" || fail "cangen 120"
cangen "$iface" -g 1 -i -I 110 -L 8 -n 100 2> "$out/cangen-110.err" || fail "cangen 110"
say "flood sent: 20000 x 0x7FF, 100 x 0x120 and 100 x 0x110 of 8 bytes"
wait_for 120 status_seen 03 || fail "no OPERATE after the flood"
status_seen 04 && fail "FAULT before any bus error"
say "OPERATE"

for s in 1 2 3; do cansend "$iface" 20000008#0000000000000000 || fail "cansend error frame"; done
sleep 1
status_seen 04 && fail "FAULT on protocol error frames (they are only counted)"
say "3 CAN_ERR_PROT error frames: still OPERATE"
cansend "$iface" 20000040#0000000000000000 || fail "cansend bus-off"
wait_for 20 status_seen 04 0600 || fail "no FAULT with code 6 (bus-off)"
say "bus-off: FAULT code 6"
sleep 1.5
cansend "$iface" "$($mk 2 3 0 0 0 0)" || fail "cansend Rearm"
wait_for 20 grep -qE "200##[0-9A-F][0-9A-F]{2}040600.*" "$out/status.log" || true
wait_for 20 bash -c "tail -n 3 '$out/status.log' | grep -qE '200##[0-9A-F][0-9A-F]{2}000000'" ||
  fail "no IDLE after the Rearm"
say "Rearm: IDLE"
cansend "$iface" "$($mk 3 4 0 0 0 0)" || fail "cansend Stop"
wait_for 20 bash -c "! kill -0 $rt 2>/dev/null || grep -q Z /proc/$rt/stat" || fail "the runner did not stop"
wait "$rt"; rc_rt=$?
wait_for 20 bash -c "! kill -0 $emu 2>/dev/null || grep -q Z /proc/$emu/stat" || fail "the emulator did not stop"
wait "$emu"; rc_emu=$?
sleep 0.3
kill -INT "$c1" "$c2" 2>/dev/null
wait "$c1" "$c2" 2>/dev/null
[[ $rc_rt -eq 0 && $rc_emu -eq 0 ]] || fail "exit codes: runner $rc_rt, emulator $rc_emu"

/usr/bin/python3 - "$out" "$tmp/drives.log" "$iface" <<'EOF' || fail "counters and logs"
import json, re, struct, sys
out, drives, iface = sys.argv[1:4]
bad = []
r = json.load(open(f"{out}/runner.json"))
e = json.load(open(f"{out}/emulator.json"))
c = r["counters"]
want = ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT", "IDLE"]
if r["states"] != want: bad.append(f"runner states {r['states']}")
if c["error_frames"] != 4 or c["bus_off"] != 1: bad.append(f"runner error frames {c['error_frames']}, bus-off {c['bus_off']}")
if c["bad_by_status"]["WrongLength"] < 50: bad.append(f"runner WrongLength {c['bad_by_status']['WrongLength']} (100 sent)")
if c["bad_by_status"]["UnknownId"] != 0: bad.append("the 0x7FF flood reached the runner through its filter")
if e["bad_frames"]["ErrorFrame"] != 4: bad.append(f"emulator error frames {e['bad_frames']['ErrorFrame']}")
if e["bad_frames"]["WrongLength"] < 50: bad.append(f"emulator WrongLength {e['bad_frames']['WrongLength']}")
if e["drives"]["voltages_clamped"] != 0: bad.append("the emulator clamped")
print(f"runner: states {' '.join(r['states'])}, fault at exit {r['fault']}, error frames {c['error_frames']}, "
      f"bus-off {c['bus_off']}, WrongLength {c['bad_by_status']['WrongLength']}, UnknownId {c['bad_by_status']['UnknownId']}, "
      f"lockstep retries {c['drive_resends']}; emulator: error frames {e['bad_frames']['ErrorFrame']}, "
      f"WrongLength {e['bad_frames']['WrongLength']}, UnknownId {e['bad_frames']['UnknownId']}")
# drives: within 20 V always; Safe with 0 V between the bus-off error frame and the Rearm
line = re.compile(r"^\((\d+\.\d+)\) \S+ ([0-9A-Fa-f]+)#(#?)(.*)$")
n = vmax = 0
after = notsafe = inflight = 0
t_busoff = None
for l in open(drives):
    m = line.match(l.strip())
    if not m: continue
    t, cid, fd, data = float(m[1]), m[2], m[3], m[4]
    if cid == "20000040": t_busoff = t; continue
    if cid != "110" or not fd: continue
    p = bytes.fromhex(data[1:])
    if len(p) != 48: continue
    n += 1
    v = [struct.unpack_from("<i", p, 8 + 4 * k)[0] * 1e-6 for k in range(8)]
    vmax = max(vmax, max(abs(x) for x in v))
    if t_busoff is not None and p[4] == 0 and not any(v):
        after += 1
    elif t_busoff is not None and after == 0 and inflight == 0:
        # The runner's cycle is read -> update -> write: a bus-off that arrives after this
        # cycle's read is acted on in the next one, so one drive already under way may
        # follow the error frame in the log.  Every later one must be Safe.
        inflight += 1
    elif t_busoff is not None:
        notsafe += 1
if n < 100: bad.append(f"only {n} drive frames recorded")
if vmax > 20 + 1e-6: bad.append(f"a drive frame at {vmax} V")
if t_busoff is None: bad.append("the bus-off error frame is not in candump's log")
# after the bus-off: Safe 0 V frames until the Rearm (the runner then stays IDLE: Safe too)
if notsafe: bad.append(f"{notsafe} drive frames after the bus-off not Safe at 0 V")
if after < 5: bad.append(f"only {after} Safe drive frames after the bus-off")
print(f"candump: {n} drive frames, max |V| {vmax:.3f} V, {after} Safe 0 V frames after the bus-off "
      f"({inflight} already under way before it), {notsafe} others")
if bad: print("; ".join(bad)); sys.exit(1)
EOF
rm -rf "$tmp"
say "PASS"
