#!/usr/bin/python3
"""gyro-sim lot's command line (issue: lot studies).

  - the embedded run of a small lot (2 threads): exit 0, a row per device in index order,
    summary.json (yield with its interval, failures by reason, the run's speed), the three
    PNGs, progress on stderr;
  - one device alone (--device I) prints exactly its row of the full run, and a part of
    the lot (--first/--count --rows-only, 1 thread) writes exactly those rows;
  - lot-summary on the rows gives the same yield and failures, and refuses rows with a
    device missing or twice, naming it;
  - bad lot files: exit 2, "gyro-sim: error: FILE:LINE: table.key: why";
  - the shipped lot files parse.
    lot_cli.py BUILD OUT"""
import json
import os
import shutil
import subprocess
import sys

BUILD, OUT = sys.argv[1:3]
SIM = os.path.join(BUILD, "bin", "gyro-sim")
SRC = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
fails = []


def run(args, rc=0, timeout=240):
    p = subprocess.run([SIM] + args, capture_output=True, text=True, timeout=timeout)
    if p.returncode != rc:
        fails.append("%s: exit %d, not %d\n%s%s" % (" ".join(args), p.returncode, rc, p.stdout[-2000:], p.stderr[-2000:]))
    return p


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        fails.append(what)


shutil.rmtree(OUT, ignore_errors=True)
os.makedirs(OUT)
LOT = os.path.join(OUT, "lot.toml")
with open(LOT, "w") as f:
    f.write('[lot]\nname = "cli"\nseed = 3\ndevices = 24\n'
            '[h_rel]\nkind = "uniform"\nlo = 0.02\nhi = 0.15\n'
            '[gap_rel]\nkind = "normal"\nmean = 0.0\nsd = 0.01\n')

full = os.path.join(OUT, "full")
p = run(["lot", LOT, "--out", full, "--jobs", "2"])
rows = open(os.path.join(full, "devices.csv")).read().splitlines()
check(len(rows) == 25 and rows[0].startswith("index,"), "devices.csv: a header and 24 rows")
check([r.split(",")[0] for r in rows[1:]] == [str(i) for i in range(24)], "rows in index order")
s = json.load(open(os.path.join(full, "summary.json")))
check(s["devices"] == 24 and s["passed"] + sum(s["failures"].values()) == 24, "summary: every device counted once")
check(s["yield_ci95"][0] <= s["yield"] <= s["yield_ci95"][1], "summary: the yield inside its interval")
check(set(s["failures"]) == {"unphysical", "identification failed", "trim refused", "out of voltage range",
                             "verification failed", "angle error"}, "summary: every failure reason listed")
check(s["run"]["devices_per_s_per_core"] > 0 and s["run"]["estimate_1e5_devices_s"]["one_core"] > 0,
      "summary: the run's speed and the 1e5-device estimate")
for png in ("lot_yield.png", "lot_histograms.png", "lot_failing_region.png"):
    check(os.path.getsize(os.path.join(full, png)) > 10000, png)
check("devices/s" in p.stderr, "progress on stderr")
print("  " + p.stdout.strip().replace("\n", "\n  "))

# One device alone, and a part of the lot, give the full run's rows byte for byte.
for i in (0, 7, 23):
    one = run(["lot", LOT, "--device", str(i)]).stdout.splitlines()
    check(one == [rows[0], rows[1 + i]], "--device %d prints its row of the full run" % i)
part = os.path.join(OUT, "part")
run(["lot", LOT, "--first", "10", "--count", "5", "--rows-only", "--out", part, "--jobs", "1", "--quiet"])
prow = open(os.path.join(part, "devices.csv")).read().splitlines()
check(prow == [rows[0]] + rows[11:16], "--first 10 --count 5 --rows-only: the same rows")
check(not os.path.exists(os.path.join(part, "summary.json")), "--rows-only writes no summary")
run(["lot", LOT, "--first", "10", "--count", "5", "--out", part], rc=2)
run(["lot", LOT, "--first", "20", "--count", "5", "--rows-only", "--out", part], rc=2)
run(["lot", LOT, "--device", "24"], rc=2)

# lot-summary on the rows: the same figures; refused when a device is missing or twice.
summ = os.path.join(OUT, "summary")
run(["lot-summary", LOT, "--rows", os.path.join(full, "devices.csv"), "--out", summ, "--quiet"])
s2 = json.load(open(os.path.join(summ, "summary.json")))
check((s2["yield"], s2["failures"], s2["yield_ci95"]) == (s["yield"], s["failures"], s["yield_ci95"]),
      "lot-summary: the same yield, interval and failures")
bad = os.path.join(OUT, "bad.csv")
with open(bad, "w") as f:
    f.write("\n".join(rows[:5] + [rows[4]] + rows[6:]) + "\n")  # device 3 twice, device 4 missing
p = run(["lot-summary", LOT, "--rows", bad, "--out", os.path.join(OUT, "bad")], rc=2)
check("missing 3" in p.stderr or "missing 4" in p.stderr, "lot-summary names the missing device: " + p.stderr.strip())
check("more than once" in p.stderr, "lot-summary names the device given twice")

# Bad lot files.
cases = [
    ('[Q]\nkind = "fixed"\nvalue = -100\n', "bad.toml:3: Q.value: impossible"),
    ('[gap_rel]\nkind = "uniform"\nlo = -2\nhi = 0.1\n', "bad.toml:3: gap_rel.lo: impossible"),
    ('[h_rel]\nkind = "normal"\nmean = 0.5\nsd = 0.2\n', "bad.toml:4: h_rel.sd: impossible: mean +- 3 sd"),
    ('[lot]\ndevices = -3\n', "bad.toml:2: lot.devices"),
    ('[lot]\nseeds = 3\n', "bad.toml:2: lot.seeds"),
    ('[lot\n', "bad.toml:1"),
]
for text, want in cases:
    path = os.path.join(OUT, "bad.toml")
    with open(path, "w") as f:
        f.write(text)
    p = run(["lot", path, "--out", os.path.join(OUT, "x")], rc=2)
    check(p.stderr.startswith("gyro-sim: error: ") and want in p.stderr, "refused: %r -> %s" % (text, p.stderr.strip()))
p = run(["lot", os.path.join(OUT, "none.toml"), "--out", os.path.join(OUT, "x")], rc=2)
check("cannot open" in p.stderr, "a missing lot file: " + p.stderr.strip())

# --set overrides, checked as the file is.
check(run(["lot", LOT, "--set", "lot.devices=5", "--device", "4"]).stdout.splitlines()[1] == rows[5],
      "--set lot.devices=5: device 4 is the same device")
run(["lot", LOT, "--set", "lot.devices=5", "--device", "5"], rc=2)
p = run(["lot", LOT, "--set", "Q.value=-1", "--set", "Q.kind=fixed", "--device", "0"], rc=2)
check("Q.value" in p.stderr and "--set" in p.stderr, "--set Q.value=-1 refused by name: " + p.stderr.strip())

# The shipped lot files and the printed configuration parse.
for name in ("lot-paper.toml", "lot-paper-wide.toml"):
    run(["lot", os.path.join(SRC, "config", name), "--device", "0"])
printed = os.path.join(OUT, "printed.toml")
with open(printed, "w") as f:
    f.write(run(["lot", "--print-config"]).stdout)
one = run(["lot", printed, "--device", "0"]).stdout.splitlines()
check(len(one) == 2, "the printed configuration is a lot file")

if fails:
    print("FAIL:\n  " + "\n  ".join(fails))
    sys.exit(1)
print("PASS")
