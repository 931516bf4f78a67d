#!/usr/bin/python3
"""Runs a command and checks its exit code AND its output (a CTest PASS_REGULAR_EXPRESSION
alone ignores the exit code, so a crash that prints the right words would pass).

    expect.py --rc 2 --stderr REGEX [--stdout REGEX] [--timeout S] -- CMD ARGS...

Fails (exit 1) naming what differed; a command killed by a signal always fails."""
import argparse
import re
import subprocess
import sys

ap = argparse.ArgumentParser()
ap.add_argument("--rc", type=int, required=True)
ap.add_argument("--stderr")
ap.add_argument("--stdout")
ap.add_argument("--timeout", type=float, default=60)
ap.add_argument("cmd", nargs=argparse.REMAINDER)
a = ap.parse_args()
cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
if not cmd:
    sys.exit("expect.py: no command")
p = subprocess.run(cmd, capture_output=True, text=True, timeout=a.timeout)
bad = []
if p.returncode < 0:
    bad.append(f"killed by signal {-p.returncode}")
elif p.returncode != a.rc:
    bad.append(f"exit code {p.returncode}, wanted {a.rc}")
for name, want, got in (("stderr", a.stderr, p.stderr), ("stdout", a.stdout, p.stdout)):
    if want is not None and not re.search(want, got, re.S):
        bad.append(f"{name} does not match {want!r}")
if bad:
    print("FAIL:", " ".join(cmd))
    for b in bad:
        print("  " + b)
    print("--- stdout\n" + p.stdout[-2000:] + "--- stderr\n" + p.stderr[-2000:])
    sys.exit(1)
print(f"ok: exit {p.returncode}: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ''}")
