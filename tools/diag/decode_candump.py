#!/usr/bin/python3
"""Decodes a candump -L log of the gyro-hil bus: one line per frame, then a summary.

Usage:
  decode_candump.py [options] LOG|-
    -                   read standard input (e.g. candump -L vcan0 | decode_candump.py -)
    --config FILE.toml  IDs, scalings and electrode maps from the file's [bus] table
                        (default: the BusConfig defaults, as in tools/gyro-hil.dbc)
    --only NAMES        comma list of frame names to print (Status,AngleOutput,
                        FeTelemetry,...; IsoTpData and IsoTpFlowControl for the record
                        transfer's ISO-TP frames)
    --fields NAMES      comma list of fields to print (e.g. state,fault_code)
    --changes           print a frame only when its printed fields changed
    --no-frames         summary only          --no-summary   frames only
    --abs-time          absolute timestamps (default: seconds since the first line)
    --json FILE         also write the summary as JSON
    --strict            exit 1 if any frame was bad, lost or unknown
Exit status: 0 decoded (bad frames are reported, not fatal); 1 --strict and something
was wrong; 2 unreadable file or malformed log (the message names the line).

An independent reader: lines are parsed by python-can's CanutilsLogReader, frames are
decoded by tools/diag/gyroframes.py (written from the layout in
drivers/bus/include/gyro/bus/codec.hpp and docs/frontend.md §4), not by the C++ code
whose output it checks.  The front-end mode's ISO-TP frames (docs/frontend.md §6) are
shown by their protocol control information and counted apart.
Sequence counters are tracked per frame type (each sender numbers each of its frame
types on its own): gaps (and frames lost in them), duplicates and out-of-order frames.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections import Counter, OrderedDict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gyroframes as gf  # noqa: E402

try:
    import can  # python3-can
except ImportError:  # pragma: no cover - told clearly below
    can = None

CAN_ERR_FLAG = 0x20000000

_LINE = re.compile(
    r"^\((?P<sec>\d+)\.(?P<usec>\d+)\)\s+(?P<iface>\S+)\s+"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<rest>\S*)(?:\s+(?P<dir>[TRtr]))?\s*$")
_HEX = re.compile(r"^(?:[0-9A-Fa-f]{2}\.?)*$")


class LogFormatError(Exception):
    def __init__(self, lineno: int, message: str, text: str):
        super().__init__(f"line {lineno}: {message}: {text[:120]!r}")
        self.lineno = lineno


def normalise(text: str, lineno: int) -> tuple[str, bool]:
    """Checks one candump -L line strictly and returns (a line python-can parses,
    is_error_frame).  Raises LogFormatError naming the line."""
    m = _LINE.match(text)
    if not m:
        raise LogFormatError(lineno, "not a candump -L line '(sec.usec) iface ID#DATA'",
                             text)
    rest = m["rest"]
    ident = int(m["id"], 16)
    fd = rest.startswith("#")
    if fd:
        if len(rest) < 2 or rest[1] not in "0123456789ABCDEFabcdef":
            raise LogFormatError(lineno, "CAN FD frame without its flags digit", text)
        flags, data = rest[1], rest[2:]
    else:
        flags, data = None, rest
        if re.fullmatch(r"[Rr]\d?", data):
            return text, False
        data = re.sub(r"_[0-9A-Fa-f]$", "", data)  # classic _<dlc> suffix
    if not _HEX.match(data):
        raise LogFormatError(lineno, "bad data hex (odd digit count or not hex)", text)
    data = data.replace(".", "")
    nbytes = len(data) // 2
    if (not fd and nbytes > 8) or nbytes > 64:
        raise LogFormatError(lineno, f"{nbytes} data bytes is too long", text)
    if fd and nbytes not in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64):
        raise LogFormatError(lineno, f"{nbytes} bytes is not a CAN FD length", text)
    frame = f"{m['id']}#" + (f"#{flags}" if fd else "") + data
    line = f"({m['sec']}.{m['usec']}) {m['iface']} {frame}"
    if m["dir"]:
        line += " " + m["dir"].upper()
    is_err = len(m["id"]) == 8 and bool(ident & CAN_ERR_FLAG)
    return line + "\n", is_err


class CheckedLines:
    """A file-like object for can.CanutilsLogReader that validates each line first and
    remembers the line number and error-frame flag of the line it handed out last."""

    def __init__(self, f):
        self.f = f
        self.lineno = 0
        self.is_error = False

    def read(self, *a):  # present so that python-can takes us as a file object
        raise NotImplementedError

    def write(self, *a):
        raise NotImplementedError

    def close(self):
        pass

    def __iter__(self):
        for raw in self.f:
            self.lineno += 1
            text = raw.rstrip("\r\n")
            if not text.strip():
                continue
            try:
                line, self.is_error = normalise(text, self.lineno)
            except LogFormatError as e:
                if not raw.endswith("\n"):
                    raise LogFormatError(self.lineno, "truncated last line", text) from e
                raise
            yield line


class SeqTrack:
    def __init__(self, bits: int):
        self.mod = 1 << bits
        self.last = None
        self.in_order = self.gaps = self.lost = self.duplicates = self.out_of_order = 0

    def update(self, seq: int) -> str:
        if self.last is None:
            self.last = seq
            return "first"
        d = (seq - self.last) % self.mod
        if d == 1:
            self.in_order += 1
            self.last = seq
            return "in_order"
        if d == 0:
            self.duplicates += 1
            return "duplicate"
        if d < self.mod // 2:
            self.gaps += 1
            self.lost += d - 1
            self.last = seq
            return f"gap of {d - 1}"
        self.out_of_order += 1
        return "out of order"

    def as_dict(self) -> dict:
        return {"in_order": self.in_order, "gaps": self.gaps, "lost": self.lost,
                "duplicates": self.duplicates, "out_of_order": self.out_of_order}


def fmt(key: str, v) -> str:
    if isinstance(v, float):
        return f"{key}={v:.10g}" if key[:2] in ("C_", "V_") else f"{key}={v:.7g}"
    return f"{key}={v}"


def isotp_text(data: bytes) -> str:
    """One ISO-TP frame as text: its type and PCI fields."""
    try:
        pci = gf.isotp_pci(data)
    except gf.DecodeError as e:
        return f"BAD {e.kind}: {e}"
    fields = " ".join(f"{k}={v}" for k, v in pci.items() if k != "payload")
    return f"{fields} len={len(data)}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="decode_candump.py",
                                description=__doc__.split("\n")[0])
    p.add_argument("log")
    p.add_argument("--config")
    p.add_argument("--only")
    p.add_argument("--fields")
    p.add_argument("--changes", action="store_true")
    p.add_argument("--no-frames", action="store_true")
    p.add_argument("--no-summary", action="store_true")
    p.add_argument("--abs-time", action="store_true")
    p.add_argument("--json")
    p.add_argument("--strict", action="store_true")
    a = p.parse_args(argv)
    prog = "decode_candump"
    if can is None:
        print(f"{prog}: error: python3-can is not installed (apt-get install python3-can)",
              file=sys.stderr)
        return 2
    try:
        cfg = gf.BusConfig.from_toml(a.config) if a.config else gf.BusConfig()
    except (OSError, ValueError) as e:
        print(f"{prog}: error: {a.config}: {e}", file=sys.stderr)
        return 2
    ids = cfg.ids()
    isotp_ids = cfg.isotp_ids()
    only = set(a.only.split(",")) if a.only else None
    known = list(gf.LENGTHS) + list(isotp_ids.values())
    if only and not only <= set(known):
        print(f"{prog}: error: --only names one of {', '.join(known)}", file=sys.stderr)
        return 2
    fields = a.fields.split(",") if a.fields else None
    src_name = "<stdin>" if a.log == "-" else a.log
    try:
        f = sys.stdin if a.log == "-" else open(a.log, "r", encoding="ascii",
                                               errors="replace")
    except OSError as e:
        print(f"{prog}: error: cannot open {a.log}: {e.strerror}", file=sys.stderr)
        return 2

    counts: Counter = Counter()
    bad: Counter = Counter()            # by codec status
    bad_by_frame: Counter = Counter()
    unknown: Counter = Counter()
    isotp: Counter = Counter()
    seq = OrderedDict((n, SeqTrack(gf.SEQ_BITS[n])) for n in gf.LENGTHS)
    last_printed: dict = {}
    error_frames = 0
    t0 = t_last = None
    frames = 0
    lines = CheckedLines(f)
    out = sys.stdout
    try:
        for msg in can.CanutilsLogReader(lines):
            frames += 1
            t = msg.timestamp
            if t0 is None:
                t0 = t
            t_last = t
            ts = f"{t:.6f}" if a.abs_time else f"{t - t0:.6f}"
            if lines.is_error or msg.is_error_frame:
                error_frames += 1
                if not a.no_frames:
                    print(f"{ts} ERROR_FRAME", file=out)
                continue
            name = ids.get(msg.arbitration_id) if msg.is_extended_id == cfg.extended_ids \
                else None
            if name is None and msg.is_extended_id == cfg.extended_ids \
                    and msg.arbitration_id in isotp_ids:
                name = isotp_ids[msg.arbitration_id]
                isotp[name] += 1
                if not a.no_frames and (only is None or name in only):
                    print(f"{ts} {name} " + isotp_text(bytes(msg.data or b"")), file=out,
                          flush=a.log == "-")
                continue
            if name is None:
                unknown[f"0x{msg.arbitration_id:X}"] += 1
                if not a.no_frames and only is None:
                    print(f"{ts} unknown id 0x{msg.arbitration_id:X} "
                          f"len {len(msg.data or b'')}", file=out)
                continue
            counts[name] += 1
            data = bytes(msg.data or b"")
            try:
                if not msg.is_fd or msg.is_remote_frame:
                    raise gf.DecodeError("WrongLength", f"{name}: not a CAN FD data frame")
                values = gf.decode(name, data, cfg)
            except gf.DecodeError as e:
                bad[e.kind] += 1
                bad_by_frame[name] += 1
                if not a.no_frames and (only is None or name in only):
                    print(f"{ts} {name} BAD {e.kind}: {e}", file=out)
                continue
            event = seq[name].update(values["seq"])
            if a.no_frames or (only is not None and name not in only):
                continue
            shown = [(k, values[k]) for k in (fields or values) if k in values]
            if a.changes:
                key = tuple(kv for kv in shown if kv[0] != "seq")
                if last_printed.get(name) == key:
                    continue
                last_printed[name] = key
            note = f"  [{event}]" if event.startswith(("gap", "dup", "out")) else ""
            print(f"{ts} {name} " + " ".join(fmt(k, v) for k, v in shown) + note,
                  file=out, flush=a.log == "-")
    except LogFormatError as e:
        print(f"{prog}: error: {src_name}: {e}", file=sys.stderr)
        return 2
    except (ValueError, IndexError) as e:  # python-can refused a line we let through
        print(f"{prog}: error: {src_name}: line {lines.lineno}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    finally:
        if f is not sys.stdin:
            f.close()

    summary = {
        "lines": lines.lineno,
        "frames": frames,
        "duration_s": (t_last - t0) if t0 is not None else 0.0,
        "counts": {n: counts[n] for n in gf.LENGTHS},
        "bad_frames": sum(bad.values()),
        "bad_by_status": dict(bad),
        "bad_by_frame": dict(bad_by_frame),
        "crc_failures": bad["BadCheck"],
        "error_frames": error_frames,
        "unknown_ids": dict(unknown),
        "isotp": {n: isotp[n] for n in isotp_ids.values()},
        "sequence": {f"{gf.SENDERS[n]}/{n}": s.as_dict() for n, s in seq.items()
                     if counts[n]},
    }
    if not a.no_summary:
        print(f"summary: {summary['lines']} lines, {frames} frames, "
              f"{summary['duration_s']:.6f} s", file=out)
        print(f"  {'frame':<18} {'id':>6} {'count':>8} {'bad':>6} {'gaps':>6} {'lost':>6}"
              f" {'dup':>5} {'ooo':>5}", file=out)
        for n in gf.LENGTHS:
            if not counts[n] and n not in gf.SAMPLE_MODE_FRAMES:
                continue  # the front-end mode's rows when it is on the bus
            s = seq[n]
            print(f"  {n:<18} {cfg.id_of(n):#6x} {counts[n]:>8} {bad_by_frame[n]:>6} "
                  f"{s.gaps:>6} {s.lost:>6} {s.duplicates:>5} {s.out_of_order:>5}",
                  file=out)
        print(f"  CRC failures: {bad['BadCheck']}; other bad frames: "
              + (", ".join(f"{k} {v}" for k, v in bad.items() if k != "BadCheck")
                 or "none"), file=out)
        if sum(isotp.values()):
            print("  ISO-TP frames: " + ", ".join(f"{n} {isotp[n]}" for n in isotp_ids.values()),
                  file=out)
        print(f"  error frames: {error_frames}; unknown IDs: "
              + (", ".join(f"{k} x{v}" for k, v in unknown.items()) or "none"), file=out)
        for n, s in seq.items():
            if counts[n]:
                print(f"  seq {gf.SENDERS[n]}/{n}: {s.gaps} gaps ({s.lost} lost), "
                      f"{s.duplicates} duplicates, {s.out_of_order} out of order",
                      file=out)
    if a.json:
        with open(a.json, "w") as jf:
            json.dump(summary, jf, indent=2)
    if a.strict and (summary["bad_frames"] or error_frames or unknown
                     or any(s.lost or s.duplicates or s.out_of_order for s in seq.values())):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
