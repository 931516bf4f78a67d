#!/usr/bin/python3
"""Bus load of a candump -L log: the wire time of every frame over the time it covers.

Usage:
  busload.py [options] LOG|-
    -                     read standard input
    --nominal-bps R       arbitration bit rate (default 1e6)
    --data-bps R          data-phase bit rate of FD frames with BRS (default 5e6)
    --window-ms W         window length for the per-window loads (default 100)
    --from S, --to T      only frames in [S, T), seconds since the log's first frame;
                          the overall load is over T - S (without --to: from S, default
                          the first frame, to the last frame)
    --no-stuffing         count no stuff bits (default: the worst case)
    --max-load X          exit 1 when the overall load or a window's exceeds X
    --json FILE           write the result as JSON (- for standard output, then no text)
Exit status: 0; 1 --max-load exceeded; 2 unreadable file or malformed log (the message
names the line).

An independent counter, written from the Linux kernel's include/linux/can/length.h (as
docs/frontend.md §7 states it), not from the project's C++ (drivers/bus/bitrate.hpp):
  classic CAN: stuff(header + 8n + 15 CRC) + 10 + 3 bits, header 19 (11-bit ID) or 39;
               remote frames carry no data; every bit at the nominal rate;
  CAN FD:      stuff(header + 8n) + CRC field (28 up to 16 bytes, else 33) + 9 + 3 bits,
               header 22 or 41; with BRS the stuffed arbitration (17 or 36 bits), the
               CRC delimiter, the 9 footer and 3 intermission bits go at the nominal
               rate, the rest at the data rate;
  stuff(b) = b + (b - 1) // 4 in the worst case.
Error frames take no wire time here (they are counted).  A frame belongs to the window
of its timestamp (candump's receive time).
"""

from __future__ import annotations

import argparse
import json
import re
import sys

CAN_ERR_FLAG = 0x20000000
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

_LINE = re.compile(
    r"^\((?P<t>\d+\.\d+)\)\s+\S+\s+(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<rest>\S*)"
    r"(?:\s+[TRtr])?\s*$")


class LogError(Exception):
    pass


def stuffed(bits: int, stuffing: bool) -> int:
    return bits + (bits - 1) // 4 if stuffing and bits > 0 else bits


def frame_bits(fd: bool, eff: bool, n: int, brs: bool, stuffing: bool = True) -> tuple:
    """(nominal bits, data bits) of one frame of n data bytes, intermission included."""
    if not fd:
        total = stuffed((39 if eff else 19) + 8 * n + 15, stuffing) + 10 + 3
        return total, 0
    total = stuffed((41 if eff else 22) + 8 * n, stuffing) + (28 if n <= 16 else 33) + 9 + 3
    if not brs:
        return total, 0
    nominal = stuffed(36 if eff else 17, stuffing) + 1 + 9 + 3
    return nominal, total - nominal


def parse_line(text: str, lineno: int) -> tuple | None:
    """(time_s, id, eff, fd, brs, n, is_error) of one candump -L line; None if blank."""
    if not text.strip():
        return None
    m = _LINE.match(text)
    if not m:
        raise LogError(f"line {lineno}: not a candump -L line: {text[:100]!r}")
    ident, eff, rest = int(m["id"], 16), len(m["id"]) == 8, m["rest"]
    if eff and ident & CAN_ERR_FLAG:
        return float(m["t"]), ident, eff, False, False, 0, True
    fd = rest.startswith("#")
    if fd:
        if len(rest) < 2 or not re.fullmatch(r"[0-9A-Fa-f]", rest[1]):
            raise LogError(f"line {lineno}: CAN FD frame without its flags digit")
        brs, data = bool(int(rest[1], 16) & 1), rest[2:]
    else:
        brs, data = False, rest
        if re.fullmatch(r"[Rr]\d?", data):  # remote frame: no data on the wire
            data = ""
        data = re.sub(r"_[0-9A-Fa-f]$", "", data)
    data = data.replace(".", "")
    if len(data) % 2 or not re.fullmatch(r"[0-9A-Fa-f]*", data):
        raise LogError(f"line {lineno}: bad data hex")
    n = len(data) // 2
    if (not fd and n > 8) or (fd and n not in FD_LENGTHS):
        raise LogError(f"line {lineno}: {n} data bytes is not a {'CAN FD' if fd else 'CAN'} length")
    return float(m["t"]), ident, eff, fd, brs, n, False


def read_frames(f) -> list:
    frames = []
    for lineno, raw in enumerate(f, 1):
        rec = parse_line(raw.rstrip("\r\n"), lineno)
        if rec is not None:
            frames.append(rec)
    return frames


def bus_load(frames: list, nominal_bps: float, data_bps: float, window_s: float,
             t_from: float | None = None, t_to: float | None = None,
             stuffing: bool = True) -> dict:
    """The overall load, per window and per ID of the frames (see the module's text)."""
    t0 = frames[0][0] if frames else 0.0
    lo = 0.0 if t_from is None else t_from
    chosen = [r for r in frames if r[0] - t0 >= lo and (t_to is None or r[0] - t0 < t_to)]
    errors = sum(1 for r in chosen if r[6])
    chosen = [r for r in chosen if not r[6]]
    if t_to is not None:
        span = t_to - lo
    else:
        span = (chosen[-1][0] - t0 - lo) if chosen else 0.0
    windows: dict = {}
    by_id: dict = {}
    busy = 0.0
    bits_total = 0
    for t, ident, eff, fd, brs, n, _ in chosen:
        nom, dat = frame_bits(fd, eff, n, brs, stuffing)
        wire = nom / nominal_bps + dat / data_bps
        busy += wire
        bits_total += nom + dat
        k = int((t - t0 - lo) // window_s)
        w = windows.setdefault(k, [0, 0.0])
        w[0] += 1
        w[1] += wire
        key = f"0x{ident:08X}" if eff else f"0x{ident:03X}"
        e = by_id.setdefault(key, {"frames": 0, "bits": 0, "wire_s": 0.0})
        e["frames"] += 1
        e["bits"] += nom + dat
        e["wire_s"] += wire
    n_windows = max(windows) + 1 if windows else 0
    if t_to is not None:
        n_windows = max(n_windows, int(-(-span // window_s)))
    rows = [{"t_s": lo + k * window_s, "frames": windows.get(k, [0, 0.0])[0],
             "load": windows.get(k, [0, 0.0])[1] / window_s} for k in range(n_windows)]
    for e in by_id.values():
        e["load"] = e["wire_s"] / span if span > 0 else None
    return {
        "nominal_bps": nominal_bps, "data_bps": data_bps, "stuffing": stuffing,
        "window_s": window_s, "from_s": lo, "span_s": span, "frames": len(chosen),
        "error_frames": errors, "bits": bits_total, "wire_s": busy,
        "load": busy / span if span > 0 else None,
        "peak_window_load": max((r["load"] for r in rows), default=0.0),
        "windows": rows, "by_id": dict(sorted(by_id.items())),
    }


def print_text(r: dict, out) -> None:
    load = "n/a (span 0)" if r["load"] is None else f"{100 * r['load']:.2f} %"
    print(f"bus load: {load} over {r['span_s']:.6f} s from {r['from_s']:.6f} s: "
          f"{r['frames']} frames, {r['bits']} bits, {1e3 * r['wire_s']:.3f} ms on the wire "
          f"at {r['nominal_bps']:g}/{r['data_bps']:g} bit/s"
          + ("" if r["stuffing"] else " (no stuffing)"), file=out)
    print(f"peak {r['window_s'] * 1e3:g} ms window: {100 * r['peak_window_load']:.2f} %; "
          f"error frames: {r['error_frames']}", file=out)
    print(f"  {'id':>10} {'frames':>8} {'bits':>10} {'load %':>8}", file=out)
    for key, e in r["by_id"].items():
        share = "n/a" if e["load"] is None else f"{100 * e['load']:.2f}"
        print(f"  {key:>10} {e['frames']:>8} {e['bits']:>10} {share:>8}", file=out)
    print(f"  {'window s':>10} {'frames':>8} {'load %':>8}", file=out)
    for w in r["windows"]:
        print(f"  {w['t_s']:>10.3f} {w['frames']:>8} {100 * w['load']:>8.2f}", file=out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="busload.py", description=__doc__.split("\n")[0])
    p.add_argument("log")
    p.add_argument("--nominal-bps", type=float, default=1e6)
    p.add_argument("--data-bps", type=float, default=5e6)
    p.add_argument("--window-ms", type=float, default=100.0)
    p.add_argument("--from", dest="t_from", type=float)
    p.add_argument("--to", dest="t_to", type=float)
    p.add_argument("--no-stuffing", action="store_true")
    p.add_argument("--max-load", type=float)
    p.add_argument("--json")
    a = p.parse_args(argv)
    prog = "busload"
    if not (a.nominal_bps > 0 and a.data_bps > 0 and a.window_ms > 0):
        print(f"{prog}: error: bit rates and the window must be > 0", file=sys.stderr)
        return 2
    if a.t_from is not None and a.t_to is not None and not a.t_to > a.t_from:
        print(f"{prog}: error: --to must be after --from", file=sys.stderr)
        return 2
    try:
        f = sys.stdin if a.log == "-" else open(a.log, encoding="ascii", errors="replace")
        with f:
            frames = read_frames(f)
    except OSError as e:
        print(f"{prog}: error: cannot open {a.log}: {e.strerror}", file=sys.stderr)
        return 2
    except LogError as e:
        print(f"{prog}: error: {a.log}: {e}", file=sys.stderr)
        return 2
    r = bus_load(frames, a.nominal_bps, a.data_bps, a.window_ms * 1e-3, a.t_from, a.t_to,
                 not a.no_stuffing)
    if a.json == "-":
        json.dump(r, sys.stdout, indent=2)
        print()
    else:
        print_text(r, sys.stdout)
        if a.json:
            with open(a.json, "w") as jf:
                json.dump(r, jf, indent=2)
    if a.max_load is not None and ((r["load"] or 0) > a.max_load
                                   or r["peak_window_load"] > a.max_load):
        print(f"{prog}: load above --max-load {a.max_load:g}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
