#!/usr/bin/python3
"""Runs one command and checks its exit code and its output, for CTest.

CTest's PASS_REGULAR_EXPRESSION replaces the exit-code check (a crashed program whose
output matched would pass), so process and CLI tests run through this instead:

  expect.py [--rc N] [--stdout REGEX]... [--stderr REGEX]... [--output REGEX]...
            [--not-output REGEX]... [--timeout S] [--cwd DIR] -- CMD [ARG...]

  --rc N        the exit code the command must give (default 0); a death by a signal
                is reported as -SIGNAL and never matches a non-negative N
  --stdout R    R must match somewhere in stdout (re.search, DOTALL|MULTILINE);
                repeatable, every one must match
  --stderr R    the same for stderr
  --output R    the same for stdout + stderr together
  --not-output R  R must match neither stream
  --timeout S   kill the command after S seconds (default 120): a hang fails

Exit 0 when every check holds, 1 when one fails (each failure is printed with the
command's output), 2 for a usage error.
"""
import argparse
import os
import re
import signal
import subprocess
import sys


def main(argv):
    if "--" not in argv:
        print("expect.py: usage: expect.py [checks] -- CMD [ARG...]", file=sys.stderr)
        return 2
    split = argv.index("--")
    ap = argparse.ArgumentParser(prog="expect.py")
    ap.add_argument("--rc", type=int, default=0)
    ap.add_argument("--stdout", action="append", default=[])
    ap.add_argument("--stderr", action="append", default=[])
    ap.add_argument("--output", action="append", default=[])
    ap.add_argument("--not-output", action="append", default=[])
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--cwd")
    a = ap.parse_args(argv[:split])
    cmd = argv[split + 1:]
    if not cmd:
        print("expect.py: no command after --", file=sys.stderr)
        return 2
    try:
        # Its own process group, so that a timeout also ends what it started (gyro-hil's
        # emulator and runner) instead of leaving them on the bus.
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, errors="replace",
                             cwd=a.cwd, start_new_session=True)
    except OSError as e:
        print(f"expect.py: cannot run {cmd[0]}: {e}", file=sys.stderr)
        return 1
    try:
        out, err = p.communicate(timeout=a.timeout)
        rc = p.returncode
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        out, err = p.communicate()
        rc = None
    sys.stdout.write(out)
    sys.stderr.write(err)
    fails = []
    if rc is None:
        fails.append(f"timed out after {a.timeout:g} s (a hang)")
    elif rc != a.rc:
        fails.append(f"exit code {rc}, expected {a.rc}")
    flags = re.DOTALL | re.MULTILINE
    for name, pats, text in (("stdout", a.stdout, out), ("stderr", a.stderr, err), ("output", a.output, out + err)):
        for pat in pats:
            if not re.search(pat, text, flags):
                fails.append(f"{name} does not match /{pat}/")
    for pat in a.not_output:
        if re.search(pat, out + err, flags):
            fails.append(f"output matches /{pat}/, which it must not")
    for f in fails:
        print(f"expect.py: FAIL: {f}: {' '.join(cmd)}", file=sys.stderr)
    if not fails:
        print(f"expect.py: ok: exit {rc} and output as expected", file=sys.stderr)
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
