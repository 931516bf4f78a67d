#!/usr/bin/env bash
# vcan tier check: a front-end capture saved by the diagnostics, for gyro-analyze.
#
#   capture-save.sh GYRO_EMULATOR SOURCE_DIR [IFACE]
#
# gyro-emulator plays the front-end board (loop.link = "frontend", realtime pacing at
# time_scale 0.1 so that it keeps up under emulation) on IFACE, with a read-out offset on
# both channels (3 nm / -2 nm, as a real board's C/V stage has).  tools/diag/capture.sh
# asks it for one capture (1 V along x, 0.1 s recorded) and saves the record it receives
# over the kernel's CAN_ISOTP as CSV.  Passes when
#   - capture.sh exits 0 and its CSV holds the header and 20 000 samples;
#   - the board's zero (the header's zero_x_m, zero_y_m) is the offset, within 0.5 nm
#     (it averages the settle, with noise);
#   - the emulator ends on SIGTERM with exit 0.
# The record and its configuration stay in $GYRO_VCAN_OUTDIR/capture-analyze/ (record.csv,
# capture.toml): the CTest analyze_frontend_capture analyses them as they are, on the
# host (gyro-analyze at native speed, not under the VM's emulation).
set -uo pipefail
emu_bin=$1 src=$2 iface=${3:-vcan0}
py=/usr/bin/python3
out=${GYRO_VCAN_OUTDIR:-/tmp}/capture-analyze
rm -rf "$out"
mkdir -p "$out"
vcan_name=capture-analyze
fail_logs=(emulator.out capture.err)
export GYRO_DIAG_STATE=$out PYTHON=$py
# shellcheck source=lib.sh
. "$src/tests/vcan/lib.sh"

cfg=$out/capture.toml
socketcan_config "$cfg"
export GYRO_CONFIG=$cfg
sets=(--set loop.link=frontend --set loop.mode=realtime --set loop.time_scale=0.1
      --set emulator.readout_offset_x_m=3e-9 --set emulator.readout_offset_y_m=-2e-9)
nice -n 5 "$emu_bin" --config "$cfg" "${sets[@]}" --stats-json "$out/emulator.json" > "$out/emulator.out" 2>&1 &
emu=$!; pids+=("$emu")
wait_for 20 bound "$emu" || fail "gyro-emulator did not open its socket"
sleep 0.5
gone "$emu" && fail "gyro-emulator exited early"
say "gyro-emulator (front-end board) on $iface"

t=$(date +%s.%N)
timeout -k 5 240 "$src/tools/diag/capture.sh" -v 1 -a 0 -r 0.1 -t 120 "$iface" 5 "$out/record.csv" \
  2> "$out/capture.err" || fail "capture.sh exit $?: $(tail -3 "$out/capture.err")"
say "capture.sh: $(tail -1 "$out/capture.err") ($(since "$t") s)"

kill -TERM "$emu" 2>/dev/null
wait_for 10 gone "$emu" || fail "gyro-emulator did not end on SIGTERM"
wait "$emu"; rc=$?
[[ $rc -eq 0 ]] || fail "gyro-emulator exit $rc"

"$py" - "$out" <<'EOF' || fail "record.csv"
import sys
out = sys.argv[1]
bad = []
head = {}
n = 0
for line in open(f"{out}/record.csv"):
    if line.startswith("#"):
        k, _, v = line[1:].strip().partition("=")
        head[k] = v
    elif not line.startswith("t_s"):
        n += 1
zx, zy = float(head.get("zero_x_m", "nan")), float(head.get("zero_y_m", "nan"))
print(f"record.csv: {n} samples, zero {zx * 1e9:.3f} nm / {zy * 1e9:.3f} nm (the offsets: 3 / -2 nm)")
if n != 20000: bad.append(f"{n} samples, not 20000")
if not (abs(zx - 3e-9) < 0.5e-9 and abs(zy + 2e-9) < 0.5e-9): bad.append("the board's zero is not its offset")
if bad:
    print("FAIL: " + "; ".join(bad))
    sys.exit(1)
EOF
say "PASS"
