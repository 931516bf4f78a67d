#!/usr/bin/python3
"""Process tier, bad input: the emulator killed mid-CALIBRATE over the UDP bus.

The runner must survive, go to FAULT (sample deadline) with safe drive frames (mode Safe,
every electrode 0 V), stay latched while the emulator comes back, re-arm to IDLE on the
Rearm command, calibrate again, and exit cleanly on Stop.  A third node (this script)
watches the bus in cannelloni v2 framing and sends the commands.

usage: test_kill_emulator.py BUILD_DIR SOURCE_DIR
"""
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(sys.argv[2])
sys.path.insert(0, str(SRC / "tools" / "diag"))
import gyroframes as gf  # noqa: E402

STATES = ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT"]


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def cannelloni(seq, can_id, data):
    return struct.pack(">BBBH", 2, 0, seq & 0xFF, 1) + struct.pack(">IBB", can_id, len(data) | 0x80, 1) + data


def frames(dgram):
    if len(dgram) < 5 or dgram[0] != 2:
        return
    count = struct.unpack(">H", dgram[3:5])[0]
    off = 5
    for _ in range(count):
        can_id, ln = struct.unpack(">IB", dgram[off:off + 5])
        off += 5
        if ln & 0x80:
            off += 1
            ln &= 0x7F
        yield can_id & 0x1FFFFFFF, dgram[off:off + ln]
        off += ln


def main():
    build = Path(sys.argv[1])
    work = Path(tempfile.mkdtemp(prefix="gyro-kill-"))
    me = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    me.bind(("127.0.0.1", 0))
    me.settimeout(0.05)
    ports = [free_port(), free_port(), me.getsockname()[1]]
    text = (SRC / "config" / "demo.toml").read_text()
    text = re.sub(r"udp_ports\s*=\s*\[[^\]]*\]", "udp_ports = [%d, %d, %d]" % tuple(ports), text)
    text = re.sub(r"\nsample_deadline_s\s*=[^\n]*", "\nsample_deadline_s = 0.3", text)
    cfg = work / "run.toml"
    cfg.write_text(text)
    emu_cmd = [str(build / "plant_emulator" / "gyro-emulator"), "--config", str(cfg)]
    rt = subprocess.Popen([str(build / "rt" / "gyro-rt"), "--config", str(cfg), "--json", str(work / "rt.json")],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    emu = subprocess.Popen(emu_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bus = gf.BusConfig()
    seq = [0]
    state = {"state": None, "fault": 0, "drive": None}

    def send(cmd):
        payload = gf.encode_command(cmd, seq=seq[0])
        me.sendto(cannelloni(seq[0], bus.command_id, payload), ("127.0.0.1", ports[0]))
        me.sendto(cannelloni(seq[0], bus.command_id, payload), ("127.0.0.1", ports[1]))
        seq[0] += 1

    def pump(seconds, until=None):
        end = time.time() + seconds
        while time.time() < end:
            try:
                dgram = me.recv(2048)
            except socket.timeout:
                continue
            for can_id, data in frames(dgram):
                try:
                    if can_id == bus.status_id:
                        d = gf.decode("Status", data, bus)
                        state["state"] = d["state"]
                        state["fault"] = d["fault_code"]
                    elif can_id == bus.drive_id:
                        state["drive"] = gf.decode("DriveVoltages", data, bus)
                except gf.DecodeError:
                    pass
            if until and until():
                return True
        return until() if until else True

    fails = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what, flush=True)
        if not ok:
            fails.append(what)

    try:
        check(pump(10, lambda: state["state"] is not None), "runner reports its state")
        send("start-calibration")
        check(pump(5, lambda: state["state"] in ("CALIBRATE", 1)), f"CALIBRATE (state {state['state']})")
        emu.send_signal(signal.SIGKILL)
        emu.wait()
        check(pump(5, lambda: state["state"] in ("FAULT", 4)), f"FAULT after the emulator died (state {state['state']})")
        check(state["fault"] == 1, f"fault code 1 = sample deadline (got {state['fault']})")
        state["drive"] = None
        check(pump(2, lambda: state["drive"] is not None), "drive frames keep coming in FAULT")
        d = state["drive"] or {}
        volts = [v for k, v in d.items() if str(k).startswith("V")]
        check(d.get("mode") in ("Safe", 0) and volts and all(v == 0 for v in volts),
              f"safe output: mode {d.get('mode')}, voltages {volts}")
        check(rt.poll() is None, "the runner did not crash")
        emu = subprocess.Popen(emu_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pump(1.0)
        check(state["state"] in ("FAULT", 4), "FAULT stays latched when the emulator returns")
        send("rearm")
        check(pump(5, lambda: state["state"] in ("IDLE", 0)), f"Rearm -> IDLE (state {state['state']})")
        send("start-calibration")
        check(pump(5, lambda: state["state"] in ("CALIBRATE", 1)), "calibrates again after the re-arm")
        send("stop")
        try:
            rc = rt.wait(timeout=10)
        except subprocess.TimeoutExpired:
            rc = None
        check(rc == 0, f"runner exits cleanly on Stop (exit {rc})")
    finally:
        for p in (rt, emu):
            if p.poll() is None:
                p.kill()
    print(f"{len(fails)} failed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
