#!/usr/bin/env bash
# vcan tier check: `gyro-hil demo` in front-end mode (loop.link = "frontend",
# docs/frontend.md) for real on IFACE (vcan0) over CAN FD, with can-utils' candump -L and
# isotpdump recording the same bus in the background.
#
#   demo-frontend-socketcan.sh GYRO_HIL SOURCE_DIR [IFACE]
#
# Passes when
#   - the demo exits 0 (identification, verification, the angle against DeviceTruth,
#     the bus load counted from its log against gyro-rt's stated worst case) and its
#     report says transport "socketcan", interface IFACE, no frame lost, no bad frame;
#   - gyro-rt received the record through the kernel's CAN_ISOTP socket (its record
#     channel says so); the emulator sends the segments itself over CAN_RAW
#     (docs/frontend.md §6: so that it can inject segment faults);
#   - candump's log decodes with tools/diag/decode_candump.py (python3-can's reader) with
#     no CRC failure, no other bad frame and no unknown ID, and holds every front-end
#     frame type and ISO-TP data and flow control on 0x700 / 0x701; every codec frame of
#     the log decodes with tools/gyro-hil.dbc (canmatrix), and the only IDs the DBC does
#     not list are the ISO-TP pair;
#   - `isotpdump -s 701 -d 700` shows the transfer: each record's header block as a
#     single frame, the sample blocks as first frames and consecutive frames, one flow
#     control (CTS, block size 0, STmin 600 us) for each first frame.
# Logs in $GYRO_VCAN_OUTDIR/demo-frontend-socketcan/.
set -uo pipefail
hil=$1 src=$2 iface=${3:-vcan0}
py=/usr/bin/python3
out=${GYRO_VCAN_OUTDIR:-/tmp}/demo-frontend-socketcan
rm -rf "$out"
mkdir -p "$out"
vcan_name=demo-frontend-socketcan
fail_logs=(demo.out runner.out emulator.out candump.err isotpdump.err)
# shellcheck source=lib.sh
. "$src/tests/vcan/lib.sh"

candump -L "$iface" > "$out/candump.log" 2> "$out/candump.err" &
cpid=$!; pids+=("$cpid")
isotpdump -s 701 -d 700 "$iface" > "$out/isotpdump.txt" 2> "$out/isotpdump.err" &
ipid=$!; pids+=("$ipid")
# Both have bound their sockets once they hold one (else the first frames are not seen).
wait_for 10 bound "$cpid" || fail "candump did not start"
wait_for 10 bound "$ipid" || fail "isotpdump did not start"
t=$(date +%s.%N)
# Generous: under TCG emulation, next to other CI work, a demo takes minutes.
# runner.transfer_gap_s = 3: the kernel's CAN_ISOTP socket hands the runner whole blocks
# only, so its gap timer runs from one complete block to the next.  Under emulation the
# board's lockstep loop simulates 10 ticks per answer during a transfer, and a 2060-byte
# block (33 frames) takes about half a second of wall time, not the 20 ms of STmin.
timeout -k 5 600 "$hil" demo --set loop.link=frontend --transport socketcan --interface "$iface" --out "$out" \
  --set runner.transfer_gap_s=3 > "$out/demo.out" 2>&1
rc=$?
say "demo: exit $rc in $(since "$t") s"
sleep 0.2  # the last frames into the dumps' queues
# candump ends on SIGINT; isotpdump has no handler, and a background job of a script
# ignores SIGINT, so it gets SIGTERM.
kill -INT "$cpid" 2>/dev/null
kill -TERM "$ipid" 2>/dev/null
wait_for 10 gone "$cpid" || fail "candump did not end on SIGINT"
wait_for 10 gone "$ipid" || fail "isotpdump did not end on SIGTERM"
grep -E '^(operate|bus load|PASS|FAIL|trim)' "$out/demo.out"
[[ $rc -eq 0 ]] || fail "gyro-hil demo (front-end mode) exit $rc"

"$py" "$src/tools/diag/decode_candump.py" "$out/candump.log" --no-frames --json "$out/candump.summary.json" \
  > "$out/candump.decoded.txt" 2>&1 || { cat "$out/candump.decoded.txt"; fail "decode_candump.py candump.log"; }
"$py" - "$out" "$iface" "$src/tools/gyro-hil.dbc" <<'EOF' || fail "report.json, candump.log, isotpdump"
import json, logging, re, sys
out, iface, dbc = sys.argv[1:4]
bad = []
r = json.load(open(f"{out}/report.json"))
if r["transport"] != "socketcan" or r["interface"] != iface: bad.append(f"transport {r['transport']} {r['interface']}")
if not all(r["pass"].values()): bad.append(f"pass {r['pass']}")
if r["bus"]["frames_lost"] != 0 or r["bus"]["bad_frames"] != 0: bad.append(f"bus {r['bus']}")
ch = r["frontend"]["record_channel"]
if "kernel" not in ch.get("describe", "") or ch.get("messages_received", 0) < 26:
    bad.append(f"the runner's record channel is not the kernel's CAN_ISOTP socket: {ch}")
op, L = r["operate"], r["bus_load"]
print(f"report: h {r['identified']['h_rel_pct']:.4f} % / alpha {r['identified']['alpha_deg']:.4f} deg, angle error "
      f"{100 * op['angle_error_rel']:.3f} %, max |phi - true| {op['track']['max_abs_deg']:.3f} deg, load stated "
      f"{100 * L['stated']['with_truth']:.2f} % counted {100 * L['counted']['with_truth']:.2f} % "
      f"({100 * L['counted']['without_truth']:.2f} % without DeviceTruth); record channel: {ch['describe']}")
s = json.load(open(f"{out}/candump.summary.json"))
print(f"candump.log (decode_candump.py): {s['frames']} frames, CRC failures {s['crc_failures']}, bad {s['bad_frames']}, "
      f"unknown IDs {s['unknown_ids'] or 'none'}; " + ", ".join(f"{k} {v}" for k, v in s["counts"].items() if v)
      + "; ISO-TP " + ", ".join(f"{k} {v}" for k, v in s["isotp"].items()))
if s["crc_failures"] or s["bad_frames"] or s["unknown_ids"] or s["error_frames"]: bad.append("candump.log has bad frames")
need = ("Command", "Status", "FeCommand", "FeTelemetry", "DcVoltages", "AngleRate", "DeviceTruth")
missing = [k for k in need if s["counts"].get(k, 0) == 0] + [k for k, v in s["isotp"].items() if v == 0]
if missing: bad.append(f"candump.log has no {missing}")
# Every codec frame through the DBC; the IDs it does not list must be the ISO-TP pair.
logging.disable(logging.WARNING)
import canmatrix.formats
db = canmatrix.formats.loadp_flat(dbc)
by_id = {f.arbitration_id.id: f for f in db.frames}
line = re.compile(r"^\(\d+\.\d+\) \S+ ([0-9A-F]{3})##[0-9A-F]([0-9A-F]*)$")
decoded, outside, failed = {}, {}, []
for l in open(f"{out}/candump.log"):
    m = line.match(l.strip())
    if not m:
        failed.append(l.strip()); continue
    cid, data = int(m[1], 16), bytes.fromhex(m[2])
    f = by_id.get(cid)
    if f is None:
        outside[cid] = outside.get(cid, 0) + 1; continue
    try:
        f.decode(bytearray(data))
        decoded[f.name] = decoded.get(f.name, 0) + 1
    except Exception as e:  # noqa: BLE001
        failed.append(f"{f.name}: {e}")
print(f"DBC: decoded {sum(decoded.values())} frames ({', '.join(f'{k} {v}' for k, v in sorted(decoded.items()))}); "
      f"not in the DBC: {', '.join(f'0x{k:X} x{v}' for k, v in sorted(outside.items()))}")
if failed: bad.append(f"{len(failed)} frames not decoded through the DBC, e.g. {failed[0]!r}")
if set(outside) - {0x700, 0x701}: bad.append(f"IDs neither in the DBC nor ISO-TP: {sorted(set(outside) - {0x700, 0x701})}")
# isotpdump: the two records (17 and 9 blocks), each header block a single frame.
t = open(f"{out}/isotpdump.txt").read()
n = lambda rx: len(re.findall(rx, t))  # noqa: E731
sf, ff, cf = n(r"700 +\[\d+\] +\[SF\] ln: 44 "), n(r"700 +\[64\] +\[FF\] ln: "), n(r"700 +\[\d+\] +\[CF\] sn: ")
fc = n(r"701 +\[\d+\] +\[FC\] FC: 0 = CTS # BS: 0 = off # STmin: 0xF6 = 600 us")
heads = [n(r"data: 52 01 00 00 11 00 20 00 47 59 52 43"), n(r"data: 52 02 00 00 09 00 20 00 47 59 52 43")]
print(f"isotpdump: {sf} single frames (header blocks; record 1: {heads[0]}, record 2: {heads[1]}), {ff} first frames, "
      f"{cf} consecutive frames, {fc} flow controls (CTS, BS 0, STmin 600 us)")
if sf < 2 or heads[0] < 1 or heads[1] < 1: bad.append("isotpdump: not both records' header blocks")
if ff < 16 + 8 or fc != ff or cf < 20 * ff: bad.append("isotpdump: the sample blocks' frames do not add up")
if bad:
    print("; ".join(bad)); sys.exit(1)
EOF
echo "demo-frontend-socketcan: PASS"
