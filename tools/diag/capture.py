#!/usr/bin/python3
"""Runs one front-end capture and writes its record as CSV (docs/frontend.md §5, §6).

Usage:
  capture.py IFACE ID OUT.csv [--volts V] [--axis-rad A] [--record-s S] [--seq N]
             [--st-min-us US] [--timeout S] [--gap S] [--retries N] [--config FILE]
    ID              record id 1..255
    --volts V       deflection voltage (default 1.0)
    --axis-rad A    its axis (default 0: along x)
    --record-s S    seconds recorded after the release (default 0.05)
    --seq N         FeCommand sequence number of the StartCapture (then +1 each)
    --seq-state F   the last FeCommand sequence number used: read (without --seq) and
                    written back (common.sh's per-interface counter)
    --st-min-us US  STmin the receiver asks for (default 600)
    --timeout S     seconds to wait for the first block (default 30)
    --gap S         seconds without a block after which the missing ones are asked
                    again with RequestBlocks (default 1)
    --retries N     RequestBlocks rounds (default 3)
    --config FILE   IDs from the file's [bus] table

It starts `isotprecv -s <fc id> -d <data id> -l -L 72:64:1 -m <STmin> IFACE` (can-utils;
the kernel's CAN_ISOTP socket, CAN FD), sends StartCapture with cansend, and reads the
blocks isotprecv prints (one message a line, hex bytes).  Each block is checked: its
'R' tag, record id, index, count, payload length and CRC-32 (zlib's); block 0 holds the
header (magic "GYRC", samples, sample rate, release time, zero).  It writes
t_s,x_m,y_m (t_s from the release) with the header as '# key=value' lines, and a summary
on stderr.  Exit status: 0 written; 1 the record is incomplete or inconsistent after the
retries (the message names the missing blocks); 2 bad arguments or a missing tool.
"""

from __future__ import annotations

import argparse
import os
import select
import struct
import subprocess
import sys
import time
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gyroframes as gf  # noqa: E402

MAGIC = 0x43525947  # "GYRC"


class RecordError(Exception):
    pass


def parse_block(data: bytes, record_id: int) -> tuple:
    """(index, count, payload) of one block; raises RecordError saying what is wrong."""
    if len(data) < 12:
        raise RecordError(f"{len(data)} bytes: shorter than a block")
    tag, rid, index, count, n = struct.unpack_from("<BBHHH", data, 0)
    if tag != 0x52:
        raise RecordError(f"tag 0x{tag:02X}, not 'R'")
    if len(data) != 8 + n + 4:
        raise RecordError(f"block {index}: {len(data)} bytes for a payload of {n}")
    crc = struct.unpack_from("<I", data, 8 + n)[0]
    if zlib.crc32(data[:8 + n]) != crc:
        raise RecordError(f"block {index}: CRC-32 mismatch")
    if rid != record_id:
        raise RecordError(f"block {index}: record {rid}, not {record_id}")
    if count < 1 or index >= count:
        raise RecordError(f"block {index} of {count}")
    return index, count, bytes(data[8:8 + n])


def parse_header(payload: bytes) -> dict:
    if len(payload) != 32:
        raise RecordError(f"block 0: a header of {len(payload)} bytes, not 32")
    magic, n, rate, t_ns, zx, zy = struct.unpack("<IIdQff", payload)
    if magic != MAGIC:
        raise RecordError(f"block 0: magic 0x{magic:08X}, not GYRC")
    if not rate > 0:
        raise RecordError(f"block 0: sample rate {rate}")
    return {"samples": n, "sample_rate_Hz": rate, "release_time_ns": t_ns,
            "zero_x_m": zx, "zero_y_m": zy}


def assemble(blocks: dict) -> tuple:
    """The header and the samples [(x, y)] of a complete record."""
    header = parse_header(blocks[0])
    raw = b"".join(blocks[k] for k in range(1, len(blocks)))
    if len(raw) != 8 * header["samples"]:
        raise RecordError(f"{len(raw)} sample bytes for {header['samples']} samples")
    xy = struct.unpack(f"<{2 * header['samples']}f", raw)
    return header, list(zip(xy[0::2], xy[1::2]))


def write_csv(path: str, record_id: int, header: dict, samples: list) -> None:
    with open(path, "w") as f:
        f.write(f"# record_id={record_id}\n")
        for k, v in header.items():
            f.write(f"# {k}={v!r}\n" if isinstance(v, float) else f"# {k}={v}\n")
        f.write("t_s,x_m,y_m\n")
        rate = header["sample_rate_Hz"]
        for k, (x, y) in enumerate(samples):
            f.write(f"{k / rate:.9g},{x:.9g},{y:.9g}\n")


def missing_runs(missing: list) -> list:
    """[(first, count)] of consecutive block indices."""
    runs = []
    for k in sorted(missing):
        if runs and runs[-1][0] + runs[-1][1] == k:
            runs[-1][1] += 1
        else:
            runs.append([k, 1])
    return [tuple(r) for r in runs]


def st_min_byte(us: int) -> int:
    """ISO-TP STmin: 0..127 ms, or 0xF1..0xF9 for 100..900 us."""
    if 100 <= us <= 900 and us % 100 == 0:
        return 0xF0 + us // 100
    if us % 1000 == 0 and 0 <= us // 1000 <= 127:
        return us // 1000
    raise ValueError(f"STmin {us} us is not an ISO-TP STmin")


def read_seq_state(path: str | None) -> int:
    """The sequence number after the one in path (0 without one)."""
    try:
        with open(path) as f:
            return (int(f.read().strip()) + 1) % 256
    except (TypeError, OSError, ValueError):
        return 0


def write_seq_state(path: str, last: int) -> None:
    try:
        with open(path, "w") as f:
            f.write(f"{last}\n")
    except OSError:
        pass  # as common.sh: the counter is a convenience


class Capture:
    def __init__(self, a, cfg):
        self.a, self.cfg = a, cfg
        self.seq = a.seq
        self.blocks: dict = {}
        self.count = None
        self.bad: list = []
        # isotprecv's output not yet ended by a newline: a 2 KiB block is a 6 KiB line,
        # which a slow front end (or a loaded machine) may deliver across a wait's end.
        self.buf = b""

    def send(self, code: str, arg_u8: int, args: tuple) -> None:
        data = gf.encode_fe_command(code, seq=self.seq % 256, arg_u8=arg_u8, args=args)
        self.seq += 1
        frame = gf.cansend_text(self.cfg.fe_command_id, data, self.cfg.extended_ids,
                                self.cfg.brs)
        print(f"cansend {self.a.iface} {frame}", file=sys.stderr)
        subprocess.run(["cansend", self.a.iface, frame], check=True)

    def take(self, text: str) -> None:
        try:
            index, count, payload = parse_block(bytes.fromhex(text), self.a.record_id)
        except (ValueError, RecordError) as e:
            self.bad.append(str(e))
            return
        if self.count is None:
            self.count = count
        elif count != self.count:
            self.bad.append(f"block {index}: count {count}, not {self.count}")
            return
        self.blocks[index] = payload

    def missing(self) -> list:
        return [k for k in range(self.count) if k not in self.blocks] if self.count else []

    def complete(self) -> bool:
        return self.count is not None and not self.missing()


def read_lines(proc, cap: Capture, wait_s: float) -> bool:
    """Feeds isotprecv's lines to cap until the record is complete (True) or no line
    came for wait_s (False)."""
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + wait_s
    while not cap.complete():
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            return False
        chunk = os.read(fd, 65536)
        if not chunk:
            return False  # isotprecv ended
        cap.buf += chunk
        *lines, cap.buf = cap.buf.split(b"\n")
        for ln in lines:
            if ln.strip():
                cap.take(ln.decode("ascii", "replace").replace(" ", ""))
        deadline = time.monotonic() + cap.a.gap
    return True


def run_capture(a, cfg) -> int:
    cap = Capture(a, cfg)
    hexid = (lambda i: f"{i:08X}") if cfg.extended_ids else (lambda i: f"{i:03X}")
    cmd = ["isotprecv", "-s", hexid(cfg.isotp_fc_id), "-d", hexid(cfg.isotp_data_id), "-l",
           "-L", "72:64:1", "-m", f"{st_min_byte(a.st_min_us):02X}", a.iface]
    print(" ".join(cmd), file=sys.stderr)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE)
    try:
        time.sleep(0.1)  # the socket is bound before the front end can answer
        cap.send("start-capture", a.record_id, (a.volts, a.axis_rad, a.record_s))
        done = read_lines(proc, cap, a.timeout)
        for _ in range(a.retries):
            if done or cap.count is None:
                break
            for first, n in missing_runs(cap.missing()):
                cap.send("request-blocks", a.record_id, (first, n, 0.0))
            done = read_lines(proc, cap, a.gap)
    finally:
        proc.terminate()
        proc.wait()
        if a.seq_state:
            write_seq_state(a.seq_state, (cap.seq - 1) % 256)
    for why in cap.bad:
        print(f"capture: dropped a block: {why}", file=sys.stderr)
    if cap.count is None:
        print(f"capture: error: record {a.record_id}: no block in {a.timeout:g} s",
              file=sys.stderr)
        return 1
    if not done:
        miss = cap.missing()
        print(f"capture: error: record {a.record_id}: {len(miss)} of {cap.count} blocks "
              f"missing after {a.retries} requests: {' '.join(map(str, miss))}",
              file=sys.stderr)
        return 1
    try:
        header, samples = assemble(cap.blocks)
    except RecordError as e:
        print(f"capture: error: record {a.record_id}: {e}", file=sys.stderr)
        return 1
    write_csv(a.out, a.record_id, header, samples)
    print(f"capture: record {a.record_id}: {len(samples)} samples at "
          f"{header['sample_rate_Hz']:g} Hz in {cap.count} blocks -> {a.out}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="capture.py", description=__doc__.split("\n")[0])
    p.add_argument("iface")
    p.add_argument("record_id", type=int)
    p.add_argument("out")
    p.add_argument("--volts", type=float, default=1.0)
    p.add_argument("--axis-rad", type=float, default=0.0)
    p.add_argument("--record-s", type=float, default=0.05)
    p.add_argument("--seq", type=int)
    p.add_argument("--seq-state")
    p.add_argument("--st-min-us", type=int, default=600)
    p.add_argument("--timeout", type=float, default=30.0)
    p.add_argument("--gap", type=float, default=1.0)
    p.add_argument("--retries", type=int, default=3)
    p.add_argument("--config")
    a = p.parse_args(gf.protect_negative_numbers(sys.argv[1:] if argv is None else list(argv)))
    try:
        a.seq = a.seq if a.seq is not None else read_seq_state(a.seq_state)
        if not 0 <= a.seq <= 255:
            raise ValueError("--seq must be 0..255")
        if not 1 <= a.record_id <= 255:
            raise ValueError("the record id must be 1..255")
        if not (a.timeout > 0 and a.gap > 0 and a.retries >= 0 and a.record_s > 0):
            raise ValueError("--timeout, --gap and --record-s must be > 0, --retries >= 0")
        st_min_byte(a.st_min_us)
        # refuses arguments that are no float32 before anything starts
        gf.encode_fe_command("start-capture", 0, a.record_id, (a.volts, a.axis_rad, a.record_s))
        cfg = gf.BusConfig.from_toml(a.config) if a.config else gf.BusConfig()
        return run_capture(a, cfg)
    except (ValueError, OSError) as e:
        print(f"capture.py: error: {e}", file=sys.stderr)
        return 2
    except subprocess.CalledProcessError as e:
        print(f"capture.py: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
