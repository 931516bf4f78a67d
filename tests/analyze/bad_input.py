#!/usr/bin/python3
"""Bad input to `gyro-analyze discrepancy`: every case must get a clear error naming the
line or field on stderr and exit code 2 -- never a crash (a signal), never a report.
    bad_input.py BUILD SOURCE OUTDIR"""
import os
import re
import subprocess
import sys

build, source, out = sys.argv[1:4]
os.makedirs(out, exist_ok=True)
analyze = os.path.join(build, "bin", "gyro-analyze")

# A good record to break: 60 ms of the emulator's ring-down.
good = os.path.join(out, "good.csv")
subprocess.run([os.path.join(build, "bin", "gyro-emulator"), "--config",
                os.path.join(source, "config", "gyro-hil.toml"), "--record-csv", good, "--record-s", "0.06"],
               check=True, capture_output=True)
lines = open(good).read().splitlines()
hdr = next(i for i, l in enumerate(lines) if not l.startswith("#"))
body = lines[hdr + 1:]


def write(name, text):
    p = os.path.join(out, name)
    with open(p, "w") as f:
        f.write(text)
    return p


def row(k, col, value):
    cells = body[k].split(",")
    cells[col] = value
    return ",".join(cells)


L = hdr + 1  # 1-based line number of body[0] is L + 1
cases = [
    ("missing column", write("nocol.csv", "t,x\n" + "\n".join(",".join(b.split(",")[:2]) for b in body) + "\n"),
     r"nocol\.csv:1: missing required column 'y'"),
    ("non-numeric cell", write("text.csv", "\n".join(lines[:hdr + 1] + body[:10] + [row(10, 1, "1.2e-7x")] + body[11:]) + "\n"),
     r"text\.csv:%d: column 'x': '1\.2e-7x' is not a number" % (L + 11)),
    ("non-increasing time", write("time.csv", "\n".join(lines[:hdr + 1] + body[:20] + [row(20, 0, body[18].split(",")[0])] + body[21:]) + "\n"),
     r"time\.csv:%d: column 't': time .* does not increase" % (L + 21)),
    ("NaN", write("nan.csv", "\n".join(lines[:hdr + 1] + body[:30] + [row(30, 2, "nan")] + body[31:]) + "\n"),
     r"nan\.csv:%d: column 'y': nan is not finite" % (L + 31)),
    ("short row", write("cells.csv", "\n".join(lines[:hdr + 1] + body[:5] + ["0.1,0.2"] + body[6:]) + "\n"),
     r"cells\.csv:%d: 2 cells, the header \(line %d\) has %d" % (L + 6, L, len(lines[hdr].split(",")))),
    ("too short to fit", write("short.csv", "\n".join(lines[:hdr + 1] + body[:150]) + "\n"),
     r"short\.csv: record too short to fit: 150 samples"),
    ("no motion", write("still.csv", "t,x,y\n" + "".join("%g,0,0\n" % (k * 5e-6) for k in range(20000))),
     r"still\.csv: no motion in the record"),
    ("empty file", write("empty.csv", ""), r"empty\.csv: no header row"),
    ("missing file", os.path.join(out, "nothere.csv"), r"nothere\.csv: cannot open"),
    ("bad metadata", write("meta.csv", "# mass_kg=-1\n" + "\n".join(lines[hdr:]) + "\n"),
     r"meta\.csv:1: metadata mass_kg: '-1' is not a positive number"),
]

# A bus log (a short calibration over the UDP bus), then truncated mid-line and garbled.
rec = os.path.join(out, "rec")
subprocess.run([os.path.join(build, "bin", "gyro-hil"), "record", "--seconds", "0.002", "--transport", "udp",
                "--out", rec], check=True, capture_output=True)
log = open(os.path.join(rec, "bus.log")).read().splitlines()
cases.append(("truncated log", write("trunc.log", "\n".join(log[:200]) + "\n" + log[200][:25]),
              r"trunc\.log:201: truncated"))
cases.append(("garbled log line", write("garbled.log", "\n".join(log[:50] + ["(1.0) vcan0 12G#00"] + log[50:]) + "\n"),
              r"garbled\.log:51: "))
cases.append(("log of another bus", write("foreign.log", "".join("(%d.000000) vcan0 123#0011\n" % k for k in range(100))),
              r"foreign\.log: no capacitance frames \(ID 0x120\)"))

fails = 0
for what, path, pattern in cases:
    p = subprocess.run([analyze, "discrepancy", path, "--quiet"], capture_output=True, text=True, timeout=120)
    ok = p.returncode == 2 and re.search(pattern, p.stderr) is not None and "gyro-analyze: error:" in p.stderr
    print("%-20s exit %3d  %s  %s" % (what, p.returncode, "ok  " if ok else "FAIL", p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "(no message)"))
    if not ok:
        fails += 1
        print("   expected exit 2 and /%s/" % pattern)
sys.exit(1 if fails else 0)
