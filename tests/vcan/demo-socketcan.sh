#!/usr/bin/env bash
# vcan tier check: `gyro-hil demo --transport socketcan` for real on IFACE (vcan0), with
# can-utils' candump -L recording the same bus in the background.
#
#   demo-socketcan.sh GYRO_HIL SOURCE_DIR [IFACE]
#
# Passes when
#   - the demo exits 0 (identified h, alpha within 0.05 % / 0.05 deg of the truth, the
#     angle within 1 % of -int Omega dt) and its report says transport "socketcan",
#     interface IFACE, no frame lost, no bad frame;
#   - candump's log decodes with tools/diag/decode_candump.py (python3-can's reader)
#     with zero CRC failures and no other bad frame, and holds every frame type;
#   - the demo's own bus.log is candump -L: every line in candump -L form, and each frame
#     in both logs (same kernel receive time and ID) has the same line in both (the FD
#     flags digit included); frames either socket dropped are in one log only.
# Logs in $GYRO_VCAN_OUTDIR/demo-socketcan/.
set -uo pipefail
hil=$1 src=$2 iface=${3:-vcan0}
py=/usr/bin/python3
out=${GYRO_VCAN_OUTDIR:-/tmp}/demo-socketcan
rm -rf "$out"
mkdir -p "$out"
fail() { echo "demo-socketcan: FAIL: $*"; exit 1; }
since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}'; }

candump -L "$iface" > "$out/candump.log" 2> "$out/candump.err" &
cpid=$!
# candump has bound its socket once it holds one (else the first frames are not seen).
for _ in $(seq 100); do
  ls -l "/proc/$cpid/fd" 2>/dev/null | grep -q 'socket:' && break
  sleep 0.05
done
t=$(date +%s.%N)
# Generous: under TCG emulation, next to other CI work, the demo has taken from 60 s to
# over 150 s (the VM and the CTest test have their own, longer limits).
timeout -k 5 420 "$hil" demo --transport socketcan --interface "$iface" --out "$out" \
  --json "$out/report-copy.json" > "$out/demo.out" 2>&1
rc=$?
echo "demo: exit $rc in $(since "$t") s"
sleep 0.2  # the last frames into candump's queue
kill -INT "$cpid" 2>/dev/null
wait "$cpid" 2>/dev/null
tail -n 12 "$out/demo.out"
[[ $rc -eq 0 ]] || { cat "$out/runner.out" "$out/emulator.out" 2>/dev/null | tail -n 20; fail "gyro-hil demo exit $rc"; }

# candump's log through the independent decoder (python-can's CanutilsLogReader), then
# the report and the comparison of the two logs (one python3 start: slow under emulation).
"$py" "$src/tools/diag/decode_candump.py" "$out/candump.log" --no-frames --json "$out/candump.summary.json" \
  > "$out/candump.decoded.txt" 2>&1 || { cat "$out/candump.decoded.txt"; fail "decode_candump.py candump.log"; }
"$py" - "$out" "$iface" <<'EOF' || fail "report.json, candump.log, bus.log"
import json, re, sys
out, iface = sys.argv[1:3]
bad = []
r = json.load(open(f"{out}/report.json"))
if r["transport"] != "socketcan": bad.append(f"transport {r['transport']!r}")
if r["interface"] != iface: bad.append(f"interface {r['interface']!r}")
if not all(r["pass"].values()): bad.append(f"pass {r['pass']}")
if r["bus"]["frames_lost"] != 0 or r["bus"]["bad_frames"] != 0: bad.append(f"bus {r['bus']}")
for s in ("CALIBRATE", "TRIM", "OPERATE"):
    if s not in r["states"]: bad.append(f"no {s} in {r['states']}")
print(f"report: transport {r['transport']}, interface {r['interface']}, states {' '.join(r['states'])}, "
      f"h {r['identified']['h_rel_pct']:.4f} % / alpha {r['identified']['alpha_deg']:.4f} deg "
      f"(truth {r['truth']['h_rel_pct']:.4f} / {r['truth']['alpha_deg']:.4f}), "
      f"angle error {100 * r['operate']['angle_error_rel']:.3f} %, frames lost {r['bus']['frames_lost']}, "
      f"monitor dropped {r['bus']['monitor_dropped']}, {r['loop'].get('periods_per_s', 0):.0f} periods/s")
s = json.load(open(f"{out}/candump.summary.json"))
print(f"candump.log (decode_candump.py): {s['frames']} frames, CRC failures {s['crc_failures']}, "
      f"bad {s['bad_frames']}, error frames {s['error_frames']}, unknown IDs {s['unknown_ids'] or 'none'}; "
      + ", ".join(f"{k} {v}" for k, v in s["counts"].items()))
if s["crc_failures"] or s["bad_frames"] or s["unknown_ids"]: bad.append("candump.log has bad frames")
need = ("Command", "DriveVoltages", "CapacitanceSample", "Status", "IdentifiedParams", "AngleOutput", "DeviceTruth")
missing = [k for k in need if s["counts"].get(k, 0) == 0]  # the sample mode's frames
if missing: bad.append(f"candump.log has no {missing}")
# The demo's log is candump -L: where both hold a frame (same kernel receive time and ID)
# the lines are the same text.  Each reader may lose frames to a full receive queue
# under emulation, so some lines are in one log only.
line = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]{3})##[0-9A-F][0-9A-F]*$")
def index(path):
    d, n, odd = {}, 0, []
    for l in open(path).read().splitlines():
        n += 1
        m = line.match(l)
        if not m:
            odd.append(l); continue
        d[(m[1], m[3])] = l
    return d, n, odd
cd, ncd, odd_cd = index(f"{out}/candump.log")
bl, nbl, odd_bl = index(f"{out}/bus.log")
both = cd.keys() & bl.keys()
differ = [k for k in both if cd[k] != bl[k]]
print(f"bus.log vs candump.log: {nbl} / {ncd} lines, {len(both)} frames in both, {len(differ)} of them "
      f"differ; {nbl - len(both)} only in bus.log, {ncd - len(both)} only in candump.log")
if odd_bl: bad.append(f"bus.log line not in candump -L form: {odd_bl[0]!r}")
if differ: bad.append(f"bus.log {bl[differ[0]]!r} but candump.log {cd[differ[0]]!r}")
if len(both) < 0.5 * min(nbl, ncd): bad.append("too few frames in both logs to compare")
if bad:
    print("; ".join(bad)); sys.exit(1)
EOF
echo "demo-socketcan: PASS"
