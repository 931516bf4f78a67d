#!/usr/bin/python3
"""Process tier: the fault-injection matrix over the UDP bus.

gyro-emulator and gyro-rt run as two processes, lockstep, on the UDP bus (cannelloni v2
framing on loopback); this script is a third node: it sends the commands, injects faults
(the emulator's InjectFault command, or frames of its own: replays, forgeries, corrupted,
wrong-length, unknown-ID, non-finite, error frames, a flood), records what it sees, and
checks the *defined reaction* of each case (counters in both processes' JSON, the state
sequence, the FAULT code, safe output), plus the safety limits that hold under every
case: no drive frame beyond the runner's voltage limit, Safe drive frames carry 0 V, the
emulator never had to clamp, and FAULT stays latched until an explicit Rearm.  Every
process a case starts must exit with the code the case expects (EXIT_CODES; a process the
case kills, -SIGKILL), within its timeout: a process that does not exit fails the case.

usage: fault_matrix.py BUILD_DIR SOURCE_DIR --case NAME [--out DIR]
       fault_matrix.py BUILD_DIR SOURCE_DIR --list
"""
import argparse
import json
import math
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STATES = {0: "IDLE", 1: "CALIBRATE", 2: "TRIM", 3: "OPERATE", 4: "FAULT"}
CMD = {"StartCalibration": 1, "Operate": 2, "Rearm": 3, "Stop": 4, "SetRotationProfile": 5,
       "AddPerturbation": 6, "InjectFault": 7}
ERR_FLAG, EFF_FLAG = 0x20000000, 0x80000000
CAN_ERR_PROT, CAN_ERR_BUSOFF = 0x008, 0x040
DRIVE_DEADLINE_BIT = 0x0004  # emulator: no valid drive, electrodes at 0 V
RUNNER_DEADLINE_S = 1.0      # [runner] sample_deadline_s in the matrix
EMU_DEADLINE_S = 1.5         # [emulator] deadline_s
V_LIMIT = 20.0               # [runner] voltage_limit_V (= the emulator's)
TRUTH_H, TRUTH_ALPHA = 10.0, 10.0


sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools" / "diag"))
from gyroframes import crc16_ccitt as crc16  # noqa: E402  (the diagnostics' frame codec)
from gyroframes import seal as _seal  # noqa: E402


def seal(p):
    return bytes(_seal(bytearray(p)))


def command(code, seq=0, arg_u8=0, a=(0.0, 0.0, 0.0)):
    p = bytearray(20)
    struct.pack_into("<BBBx3f", p, 0, seq & 0xFF, code, arg_u8, *a)
    return seal(p)


def datagram(seq, can_id, data, fd=True):
    ln = len(data) | (0x80 if fd else 0)
    head = struct.pack(">BBBH", 2, 0, seq & 0xFF, 1) + struct.pack(">IB", can_id, ln)
    return head + (b"\x01" if fd else b"") + data


def frames(d):
    if len(d) < 5 or d[0] != 2:
        return
    count = struct.unpack(">H", d[3:5])[0]
    off = 5
    for _ in range(count):
        can_id, ln = struct.unpack(">IB", d[off:off + 5])
        off += 5
        if ln & 0x80:
            off += 1
            ln &= 0x7F
        yield can_id, d[off:off + ln]
        off += ln


def free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class Fail(Exception):
    pass


class Rig:
    """Emulator, runner and this node on one UDP bus."""

    def __init__(self, build, src, work, runner=None, emulator=None, extra_sets=()):
        self.build, self.work = Path(build), Path(work)
        self.me = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.me.setsockopt(socket.SOL_SOCKET, 33, 32 << 20)  # SO_RCVBUFFORCE (root)
        except OSError:
            self.me.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32 << 20)
        self.me.bind(("127.0.0.1", 0))
        self.me.settimeout(0.02)
        self.ports = [free_port(), free_port(), self.me.getsockname()[1]]
        # The one configuration file, changed for this run by --set (each process takes the
        # keys of its own tables and skips the others').
        self.cfg = Path(src) / "config" / "gyro-hil.toml"
        r = {"sample_deadline_s": RUNNER_DEADLINE_S, "voltage_limit_V": V_LIMIT}
        r.update(runner or {})
        e = {"deadline_s": EMU_DEADLINE_S}
        e.update(emulator or {})
        self.sets = ["bus.udp_ports=[%d, %d, %d]" % tuple(self.ports), "bus.transport=udp"]
        self.sets += ["runner.%s=%r" % kv for kv in r.items()] + ["emulator.%s=%r" % kv for kv in e.items()]
        self.sets += list(extra_sets)
        (self.work / "run-args.txt").write_text(" ".join(self.config_args()) + "\n")
        self.seq = 0
        self.state = None
        self.fault = 0
        self.states = []          # (time, state) on every change seen in Status frames
        self.drives = []          # (time, state when seen, payload)
        self.samples = []         # (time, seq, status bits)
        self.last_sample = None   # payload of the newest sample seen
        self.sample_log = []      # payloads of recent samples (for replays)
        self.emu = self.rt = None
        self.n_emu = self.n_rt = 0
        self.procs = []           # every process started: {"name", "kind", "p", "killed"}
        self.hangs = []           # names of those that did not exit within their timeout

    # -- processes -----------------------------------------------------------------
    def config_args(self, *extra_sets):
        args = ["--config", str(self.cfg)]
        for kv in list(self.sets) + list(extra_sets):
            args += ["--set", kv]
        return args

    def start_emulator(self):
        self.n_emu += 1
        self.emu_json = self.work / ("emulator%d.json" % self.n_emu)
        self.emu = subprocess.Popen(
            [str(self.build / "bin" / "gyro-emulator"), *self.config_args(),
             "--stats-json", str(self.emu_json)],
            stdout=subprocess.DEVNULL, stderr=open(self.work / ("emulator%d.err" % self.n_emu), "w"))
        self.procs.append({"name": "emulator%d" % self.n_emu, "kind": "emulator", "p": self.emu, "killed": False})

    def start_runner(self, *extra):
        self.n_rt += 1
        self.rt_json = self.work / ("runner%d.json" % self.n_rt)
        self.rt = subprocess.Popen(
            [str(self.build / "bin" / "gyro-rt"), *self.config_args(), "--json", str(self.rt_json), *extra],
            stdout=subprocess.DEVNULL, stderr=open(self.work / ("runner%d.err" % self.n_rt), "w"))
        self.procs.append({"name": "runner%d" % self.n_rt, "kind": "runner", "p": self.rt, "killed": False})

    def kill(self, p):
        """The case's own kill: that process is expected to end by SIGKILL."""
        for e in self.procs:
            if e["p"] is p:
                e["killed"] = True
        p.send_signal(signal.SIGKILL)
        p.wait()

    def wait(self, p, name, timeout):
        """p's exit code; None (and a hang recorded) when it does not exit within timeout."""
        try:
            return p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.hangs.append(name)
            p.kill()
            p.wait()
            return None

    def check_exits(self, check, expected, timeout=30):
        """Every process started: exited within `timeout`, with the code expected for its
        kind (`expected`, e.g. {"runner": 3}; 0 unless given), or -SIGKILL when the case
        killed it.  Processes still running (a case that failed before its Stop) are ended
        and reported."""
        for e in self.procs:
            p, name = e["p"], e["name"]
            if p.poll() is None and name not in self.hangs:
                rc = self.wait(p, name, timeout)
            else:
                rc = p.returncode
            want = -signal.SIGKILL if e["killed"] else expected.get(e["kind"], 0)
            if name in self.hangs:
                check(False, f"{name} exits within {timeout} s (it did not: a hang, killed)")
            else:
                check(rc == want, f"{name} exit code {rc} (expected {want})")

    def close(self):
        for e in self.procs:
            if e["p"].poll() is None:
                e["p"].kill()
                e["p"].wait()

    # -- bus -----------------------------------------------------------------------
    def raw(self, can_id, data, to=(0, 1), fd=True):
        d = datagram(self.seq, can_id, data, fd)
        self.seq += 1
        for i in to:
            self.me.sendto(d, ("127.0.0.1", self.ports[i]))

    def cmd(self, name, arg_u8=0, a=(0.0, 0.0, 0.0), to=(0, 1)):
        self.raw(0x050, command(CMD[name], self.seq, arg_u8, a), to)

    def inject(self, kind, a0=0.0, a1=0.0, a2=0.0):
        """The emulator's InjectFault: 0 clear, 1 drop p, 2 delay s, 3 corrupt p, 4 silence s,
        5 drop burst n."""
        self.cmd("InjectFault", kind, (a0, a1, a2), to=(1,))

    recv_bytes = 256  # one UDP datagram: sample mode's frames are small

    def pump(self, seconds, until=None):
        end = time.time() + seconds
        while True:
            try:
                d = self.me.recv(self.recv_bytes)
            except socket.timeout:
                d = None
            now = time.time()
            if d:
                for can_id, data in frames(d):
                    self.on_frame(now, can_id, data)
            if until is not None and until():
                return True
            if now >= end:
                return until() if until is not None else True

    def on_frame(self, now, can_id, data):
        """Sample mode's frames: drives, samples, then the runner's Status."""
        if can_id == 0x110:
            self.drives.append((now, self.state, data))
        elif can_id == 0x120 and len(data) == 48:
            self.last_sample = data
            self.sample_log.append(data)
            if len(self.sample_log) > 4096:
                del self.sample_log[:2048]
            self.samples.append((now, struct.unpack_from("<H", data, 0)[0],
                                 struct.unpack_from("<H", data, 10)[0]))
        else:
            self.on_status(now, can_id, data)

    def on_status(self, now, can_id, data):
        """The runner's Status frame (0x200): its state and fault code."""
        if can_id == 0x200 and len(data) == 32 and crc_ok(data):
            st = STATES.get(data[1], data[1])
            self.fault = struct.unpack_from("<H", data, 2)[0]
            if st != self.state:
                self.states.append((now, st))
            self.state = st

    def wait_state(self, s, seconds=30):
        return self.pump(seconds, lambda: self.state == s)

    def stop(self, timeout=30):
        """Stop both; their JSON."""
        self.cmd("Stop")
        rc = {}
        for name, p in (("runner", self.rt), ("emulator", self.emu)):
            if p is None:
                continue
            n = next(e["name"] for e in self.procs if e["p"] is p)
            rc[name] = self.wait(p, n, timeout)  # None: a hang (recorded; check_exits fails it)
        rj = json.loads(self.rt_json.read_text()) if self.rt_json.exists() else {}
        ej = json.loads(self.emu_json.read_text()) if self.emu is not None and self.emu_json.exists() else {}
        return rc, rj, ej


# ---- checks -------------------------------------------------------------------------

class Checker:
    def __init__(self):
        self.fails = []

    def __call__(self, ok, what):
        print(("ok   " if ok else "FAIL ") + what, flush=True)
        if not ok:
            self.fails.append(what)
        return ok

    def need(self, ok, what):
        if not self(ok, what):
            raise Fail(what)


def decode_drive(p):
    mode = p[4]
    volts = [struct.unpack_from("<i", p, 8 + 4 * k)[0] * 1e-6 for k in range(8)]
    return mode, volts


def safety(check, rig, rj, ej, limit=V_LIMIT, fault_after=None):
    """The limits that hold under every fault: every drive frame within the runner's limit,
    Safe frames all 0 V, and after a FAULT (time) only Safe frames; the emulator never
    clamped (the runner never commanded beyond the device's limit)."""
    bad_crc = vmax = 0
    unsafe_safe = 0
    after_fault_not_safe = 0
    for t, st, p in rig.drives:
        if len(p) != 48 or crc16(p[:46]) != struct.unpack_from("<H", p, 46)[0]:
            bad_crc += 1
            continue
        mode, v = decode_drive(p)
        vmax = max(vmax, max(abs(x) for x in v))
        if mode == 0 and any(x != 0 for x in v):
            unsafe_safe += 1
        if fault_after is not None and t > fault_after[0] and (fault_after[1] is None or t < fault_after[1]) and mode != 0:
            after_fault_not_safe += 1
    check(len(rig.drives) > 0 and bad_crc == 0, f"{len(rig.drives)} drive frames recorded, {bad_crc} with a bad CRC")
    check(vmax <= limit + 1e-6, f"every recorded drive within the limit: max |V| = {vmax:.4f} V <= {limit} V")
    check(unsafe_safe == 0, f"Safe drive frames carry 0 V on every electrode ({unsafe_safe} do not)")
    if fault_after is not None:
        check(after_fault_not_safe == 0,
              f"only Safe drive frames while FAULT is latched ({after_fault_not_safe} others)")
    if ej:
        check(ej["drives"]["voltages_clamped"] == 0,
              f"the emulator never clamped a voltage (voltages_clamped {ej['drives']['voltages_clamped']})")


def counters(rj):
    return rj.get("counters", {})


def states_of(rj):
    return rj.get("states", [])


def identified_ok(check, rj, tol_h=0.05, tol_a=0.05):
    idn = rj.get("identified", {})
    h, a = idn.get("h_rel_pct", math.nan), idn.get("alpha_deg", math.nan)
    check(abs(h - TRUTH_H) <= tol_h and abs(a - TRUTH_ALPHA) <= tol_a,
          f"identification unaffected: h/kn {h:.4f} %, alpha {a:.4f} deg (truth 10 / 10, tol {tol_h} / {tol_a})")


def full_run(check, rig, operate_s=0.3):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("OPERATE", 90), f"reaches OPERATE (state {rig.state}, fault {rig.fault})")
    rig.pump(operate_s)


def nominal_sequence(check, rj):
    check(states_of(rj) == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "IDLE"],
          f"state sequence {states_of(rj)} (no FAULT; IDLE on Stop)")
    check(rj.get("fault") == "none", f"no fault ({rj.get('fault')})")


def rearm_and_operate(check, rig, idle_what="Rearm -> IDLE", operate_what="operates again"):
    """FAULT latched: Rearm -> IDLE, then calibrate and operate again.  The Rearm's time
    (the end of the window where only Safe drives are allowed)."""
    t_rearm = time.time()
    rig.cmd("Rearm", to=(0,))
    check.need(rig.wait_state("IDLE", 10), idle_what)
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("OPERATE", 90), operate_what)
    return t_rearm


# ---- cases --------------------------------------------------------------------------

def case_emulator_killed_operate(check, rig):
    full_run(check, rig)
    t_kill = time.time()
    rig.kill(rig.emu)
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"), "FAULT after the emulator died")
    dt = time.time() - t_kill
    check(rig.fault == 1, f"fault code 1 = sample deadline (got {rig.fault})")
    check(RUNNER_DEADLINE_S * 0.9 <= dt <= RUNNER_DEADLINE_S + 2.0,
          f"FAULT {dt:.2f} s after the kill (deadline {RUNNER_DEADLINE_S} s)")
    t_fault = time.time()
    n0 = len(rig.drives)
    rig.pump(1.0)
    check(len(rig.drives) - n0 > 50, f"drive frames keep coming in FAULT ({len(rig.drives) - n0} in 1 s)")
    check(rig.state == "FAULT" and rig.rt.poll() is None, "FAULT stays latched, the runner alive")
    rig.emu = None
    rc, rj, _ = rig.stop()
    check(rc["runner"] == 3, f"runner exits 3 (fault latched at Stop): {rc['runner']}")
    check(states_of(rj) == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT", "IDLE"],
          f"states {states_of(rj)}")
    check(rj.get("fault") == "sample deadline", f"fault {rj.get('fault')}")
    safety(check, rig, rj, {}, fault_after=(t_fault, None))


def case_emulator_killed_calibrate(check, rig):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("CALIBRATE", 10), f"CALIBRATE (state {rig.state})")
    rig.kill(rig.emu)  # mid-identification: its record is cut short
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"),
               f"FAULT after the emulator died in CALIBRATE (state {rig.state})")
    check(rig.fault == 1, f"fault code 1 = sample deadline (got {rig.fault})")
    t_fault = time.time()
    n0 = len(rig.drives)
    rig.pump(0.5)
    check(len(rig.drives) - n0 > 20, f"drive frames keep coming in FAULT ({len(rig.drives) - n0} in 0.5 s)")
    check(rig.rt.poll() is None, "the runner did not crash")
    rig.start_emulator()
    rig.pump(1.0)
    check(rig.state == "FAULT", f"FAULT stays latched when the emulator returns (state {rig.state})")
    t_rearm = rearm_and_operate(check, rig, "Rearm -> IDLE, the restarted source accepted",
                                "calibrates and operates again after the re-arm")
    rc, rj, ej = rig.stop()
    check(rc["runner"] == 0 and rc["emulator"] == 0, f"both exit 0 on Stop: {rc}")
    check(states_of(rj) == ["IDLE", "CALIBRATE", "FAULT", "IDLE", "CALIBRATE", "TRIM", "OPERATE", "IDLE"],
          f"states {states_of(rj)}")
    identified_ok(check, rj)
    safety(check, rig, rj, ej, fault_after=(t_fault, t_rearm))


def case_emulator_restarted(check, rig):
    full_run(check, rig)
    rig.kill(rig.emu)
    rig.start_emulator()  # at once: a new device, sequence from 0
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"),
               "FAULT: the restarted source's samples are not taken as the old device's")
    check(rig.fault == 1, f"fault code 1 (got {rig.fault})")
    t_fault = time.time()
    rig.pump(1.0)
    check(rig.state == "FAULT", "FAULT stays latched while the new emulator sends")
    rig.cmd("Operate", to=(0,))
    rig.cmd("StartCalibration", to=(0,))
    rig.pump(0.3)
    check(rig.state == "FAULT", "Operate / StartCalibration in FAULT: refused, still FAULT")
    t_rearm = rearm_and_operate(check, rig, operate_what="calibrates and operates again on the new source")
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(rc["runner"] == 0 and rc["emulator"] == 0, f"both exit 0 on Stop: {rc}")
    check(states_of(rj) == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT", "IDLE", "CALIBRATE", "TRIM", "OPERATE",
                            "IDLE"],
          f"states {states_of(rj)}")
    check(c["stale_samples"] + c["sequence_errors"] > 0,
          f"the new source's samples refused before the re-arm: stale {c['stale_samples']}, "
          f"sequence errors {c['sequence_errors']}")
    check(c["commands_refused"] >= 2, f"commands refused in FAULT: {c['commands_refused']}")
    check(c["faults"] == 1, f"one fault ({c['faults']})")
    safety(check, rig, rj, ej, fault_after=(t_fault, t_rearm))


def case_runner_killed(check, rig):
    full_run(check, rig)
    rig.kill(rig.rt)
    t_kill = time.time()
    # the emulator's own deadline: 0 V on its electrodes, bit 0x0004 in its samples
    ok = rig.pump(EMU_DEADLINE_S + 5, lambda: any(t > t_kill and s & DRIVE_DEADLINE_BIT for t, _, s in rig.samples))
    check.need(ok, "emulator samples carry the drive-deadline bit 0x0004 after the runner died")
    t_bit = min(t for t, _, s in rig.samples if t > t_kill and s & DRIVE_DEADLINE_BIT)
    check(EMU_DEADLINE_S * 0.9 <= t_bit - t_kill <= EMU_DEADLINE_S + 2.0,
          f"deadline bit {t_bit - t_kill:.2f} s after the kill (emulator deadline {EMU_DEADLINE_S} s)")
    rig.pump(0.5)
    n_bit = sum(1 for t, _, s in rig.samples if t > t_kill and s & DRIVE_DEADLINE_BIT)
    check(n_bit >= 3, f"the emulator keeps re-sending its last sample while tripped ({n_bit} with the bit)")
    check(rig.emu.poll() is None, "the emulator alive")
    t_restart = time.time()
    rig.state = None
    rig.start_runner()
    check.need(rig.wait_state("IDLE", 20), "a new runner comes up in IDLE")
    rig.pump(0.5)
    after = [s for t, _, s in rig.samples if t > t_restart + 0.3]
    check(after and not any(s & DRIVE_DEADLINE_BIT for s in after[-100:]),
          "the new runner's safe drives clear the emulator's deadline")
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("OPERATE", 90), "the new runner calibrates and operates")
    rc, rj, ej = rig.stop()
    check(rc["emulator"] == 0 and rc["runner"] == 0, f"both exit 0: {rc}")
    d = ej["deadline"]
    check(d["trips"] == 1 and d["recoveries"] == 1, f"emulator deadline trips {d['trips']}, recoveries {d['recoveries']}")
    check(ej["drives"]["safe"] > 0, f"the emulator got safe drives ({ej['drives']['safe']})")
    check(ej["samples"]["resends"] >= 3, f"emulator re-sends {ej['samples']['resends']}")
    nominal_sequence(check, rj)
    # The new runner calibrates a device that still rings from the killed runner's OPERATE
    # (0.1 um, Q = 10^4: a decay time of about 0.3 s of device time, against a 0.5 ms
    # settle), so its ring-down record starts from a moving state, not from rest: seen up to
    # 0.06 deg off in alpha (under ASan and load).  The bound here is for that start.
    identified_ok(check, rj, tol_h=0.05, tol_a=0.2)
    safety(check, rig, rj, ej)


def drop_case(check, rig, p):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.inject(1, p)
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("OPERATE", 120), f"reaches OPERATE with {100 * p:g} % of the samples dropped")
    rig.pump(0.3)
    rig.inject(0)
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    dropped = ej["faults_injected"]["dropped"]
    check(dropped > 0, f"emulator dropped {dropped} samples")
    check(c["drive_resends"] >= dropped, f"runner retried {c['drive_resends']} times (>= {dropped} dropped)")
    check(ej["samples"]["resends"] >= dropped, f"emulator re-sent {ej['samples']['resends']} samples")
    check(c["samples_lost"] == 0, f"no sample lost in the end: lockstep re-sends fill every gap ({c['samples_lost']})")
    check(ej["deadline"]["trips"] == 0, f"emulator deadline never tripped ({ej['deadline']['trips']})")
    nominal_sequence(check, rj)
    identified_ok(check, rj)
    safety(check, rig, rj, ej)
    check(rc == {"runner": 0, "emulator": 0}, f"exit codes {rc}")


def case_drop_1pct(check, rig):
    drop_case(check, rig, 0.01)


def case_drop_10pct(check, rig):
    drop_case(check, rig, 0.10)


def case_drop_burst_100(check, rig):
    full_run(check, rig, 0.2)
    n_drives0, n_samples0 = len(rig.drives), len(rig.samples)
    rig.inject(5, 100)
    # The burst is a stall: the runner re-sends one drive (same seq) every 5 ms until a
    # sample comes, about 100 times.  Seen on the bus as a long run of one drive seq, then
    # the samples moving on.  Counted in frames, not seconds: a loaded machine (or the
    # monitor's own lag in reading its socket) stretches and squeezes the gaps in time, and
    # the monitor may miss a few frames, so 50 of the 100 retries are enough here; the
    # runner's own count is checked below.
    st = {"i": n_drives0, "run": 0, "last": None, "best": 0, "t_end": None}
    def longest_repeat():  # incremental: pump() calls burst_over() after every datagram
        for i in range(st["i"], len(rig.drives)):
            seq = struct.unpack_from("<H", rig.drives[i][2], 0)[0]
            st["run"] = st["run"] + 1 if seq == st["last"] else 1
            st["last"] = seq
            if st["run"] > st["best"]:
                st["best"], st["t_end"] = st["run"], rig.drives[i][0]
        st["i"] = len(rig.drives)
        return st["best"]
    def burst_over():
        if longest_repeat() < 50:
            return False
        return sum(1 for t, _, _ in rig.samples[n_samples0:] if t >= st["t_end"]) > 50
    over = rig.pump(30, burst_over)
    check(over, f"one drive repeated {st['best']} times in a row (the stall of the burst), "
                "then the samples move on")
    check(rig.state == "OPERATE", f"still OPERATE after a burst of 100 lost samples (state {rig.state})")
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(ej["faults_injected"]["dropped"] == 100, f"emulator dropped {ej['faults_injected']['dropped']} (100)")
    check(c["drive_resends"] >= 100, f"runner retried {c['drive_resends']} times")
    check(c["samples_lost"] == 0, f"samples lost {c['samples_lost']}")
    nominal_sequence(check, rj)
    safety(check, rig, rj, ej)


def case_silence_beyond_deadline(check, rig):
    full_run(check, rig, 0.2)
    rig.inject(4, 0.0, RUNNER_DEADLINE_S + 1.0)
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"), "a silence longer than the deadline: FAULT")
    check(rig.fault == 1, f"fault code 1 (got {rig.fault})")
    t_fault = time.time()
    rig.pump(2.0)
    check(rig.state == "FAULT", "FAULT stays latched when the samples come back")
    t_rearm = rearm_and_operate(check, rig)
    rc, rj, ej = rig.stop()
    check(ej["faults_injected"]["silenced"] > 0, f"emulator swallowed {ej['faults_injected']['silenced']} samples")
    check(states_of(rj)[3:6] == ["OPERATE", "FAULT", "IDLE"], f"states {states_of(rj)}")
    safety(check, rig, rj, ej, fault_after=(t_fault, t_rearm))


def case_delayed(check, rig):
    full_run(check, rig, 0.2)
    rig.inject(2, 0.0, 0.0, 0.02)  # every sample 20 ms late: below the deadline
    rig.pump(1.0)
    check(rig.state == "OPERATE", f"samples 20 ms late: still OPERATE (state {rig.state})")
    rig.inject(2, 0.0, 0.0, RUNNER_DEADLINE_S + 1.0)  # beyond it
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"), "samples later than the deadline: FAULT")
    check(rig.fault == 1, f"fault code 1 (got {rig.fault})")
    t_fault = time.time()
    rig.inject(0)
    rig.pump(3.0)
    check(rig.state == "FAULT", "latched when the delayed samples arrive")
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(ej["faults_injected"]["delayed"] > 0, f"emulator delayed {ej['faults_injected']['delayed']} samples")
    check(c["stale_samples"] > 0, f"late copies of used samples counted stale, never used ({c['stale_samples']})")
    check(c["drive_resends"] > 0, f"runner retried {c['drive_resends']} times while waiting")
    check(states_of(rj) == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT", "IDLE"], f"states {states_of(rj)}")
    safety(check, rig, rj, ej, fault_after=(t_fault, None))


def case_duplicate_reorder(check, rig):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("CALIBRATE", 10), "CALIBRATE")
    n_dup = n_old = n_ahead = 0
    end = time.time() + 1.5
    while time.time() < end and rig.state == "CALIBRATE":
        rig.pump(0.003)
        if len(rig.sample_log) < 200:
            continue
        rig.raw(0x120, rig.last_sample, to=(0,))           # a duplicate of the newest
        n_dup += 1
        rig.raw(0x120, rig.sample_log[-150], to=(0,))      # an old one, late (reordered)
        n_old += 1
        # A valid frame numbered a quarter of the counter ahead.  It was +1000 once:
        # under load this script's newest sample can lag the runner by more than that
        # (50 ms of lockstep), and the frame then counted stale, not ahead (62 of 75).
        p = bytearray(rig.last_sample)
        struct.pack_into("<H", p, 0, (struct.unpack_from("<H", p, 0)[0] + 0x4000) & 0xFFFF)
        rig.raw(0x120, seal(p), to=(0,))
        n_ahead += 1
    print(f"injected {n_dup} duplicates, {n_old} old (reordered), {n_ahead} ahead")
    check.need(rig.wait_state("OPERATE", 90), "reaches OPERATE")
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    # Rounds are paced by wall time while CALIBRATE lasts: a fast machine ends it sooner.
    check(n_dup >= 20, f"{n_dup} duplicate rounds injected during CALIBRATE (>= 20)")
    check(c["stale_samples"] >= n_dup + n_old,
          f"duplicates and old samples counted stale, never used: {c['stale_samples']} >= {n_dup + n_old}")
    check(c["sequence_errors"] == n_ahead, f"samples numbered ahead refused: {c['sequence_errors']} == {n_ahead}")
    check(c["samples_lost"] == 0, f"samples lost {c['samples_lost']}")
    nominal_sequence(check, rj)
    identified_ok(check, rj)
    safety(check, rig, rj, ej)


def case_corrupted(check, rig):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.inject(3, 0.05)  # 5 % of the samples with one payload byte flipped
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("OPERATE", 120), "reaches OPERATE with 5 % of the samples corrupted")
    rig.inject(0)
    # the third node: a good payload with a wrong check, to both
    n = 0
    for _ in range(20):
        p = bytearray(rig.last_sample)
        p[46] ^= 0x5A  # the CRC itself
        rig.raw(0x120, bytes(p), to=(0,))
        d = bytearray(rig.drives[-1][2])
        d[8] ^= 0x01  # a voltage byte, CRC left as it was
        rig.raw(0x110, bytes(d), to=(1,))
        n += 1
        rig.pump(0.01)
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    corrupted = ej["faults_injected"]["corrupted"]
    check(corrupted > 0, f"emulator corrupted {corrupted} samples")
    check(c["bad_by_status"]["BadCheck"] == corrupted + n,
          f"runner: BadCheck {c['bad_by_status']['BadCheck']} == {corrupted} corrupted + {n} bad checks")
    check(ej["bad_frames"]["BadCheck"] == n, f"emulator: BadCheck {ej['bad_frames']['BadCheck']} == {n}")
    check(c["drive_resends"] >= corrupted, f"each corrupted sample recovered by a retry ({c['drive_resends']})")
    check(c["samples_lost"] == 0, f"samples lost {c['samples_lost']}")
    nominal_sequence(check, rj)
    identified_ok(check, rj)
    safety(check, rig, rj, ej)


def case_wrong_length(check, rig):
    full_run(check, rig, 0.1)
    n = 0
    for k in range(30):
        s = bytearray(rig.last_sample[:32])            # a sample of 32 bytes (valid FD length)
        rig.raw(0x120, seal(s), to=(0,))
        rig.raw(0x110, seal(bytearray(rig.drives[-1][2][:24])), to=(1,))  # a drive of 24
        rig.raw(0x050, seal(bytearray(command(CMD["Stop"])[:12])))          # a 12-byte Stop
        rig.raw(0x120, bytes(8), to=(0,), fd=False)    # a classic 8-byte frame on the sample ID
        n += 1
        rig.pump(0.005)
    rig.pump(0.2)
    check(rig.state == "OPERATE", f"still OPERATE (the 12-byte Stop was not taken) (state {rig.state})")
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(c["bad_by_status"]["WrongLength"] == 3 * n, f"runner WrongLength {c['bad_by_status']['WrongLength']} == {3 * n}")
    check(ej["bad_frames"]["WrongLength"] == 2 * n, f"emulator WrongLength {ej['bad_frames']['WrongLength']} == {2 * n}")
    nominal_sequence(check, rj)
    safety(check, rig, rj, ej)


def case_unknown_ids(check, rig):
    full_run(check, rig, 0.1)
    ids = [0x7FF, 0x051, 0x121, 0x000, EFF_FLAG | 0x120, EFF_FLAG | 0x1ABCDEF]
    n = 0
    for k in range(20):
        for i in ids:
            rig.raw(i, rig.last_sample)
            n += 1
        rig.pump(0.005)
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(c["bad_by_status"]["UnknownId"] == n, f"runner UnknownId {c['bad_by_status']['UnknownId']} == {n}")
    check(ej["bad_frames"]["UnknownId"] == n, f"emulator UnknownId {ej['bad_frames']['UnknownId']} == {n}")
    check(c["sequence_errors"] == 0 and c["stale_samples"] <= c["drive_resends"],
          f"none of them taken as a sample (sequence errors {c['sequence_errors']}; stale {c['stale_samples']}: "
          f"at most one re-sent copy per lockstep retry, {c['drive_resends']})")
    nominal_sequence(check, rj)
    safety(check, rig, rj, ej)


def case_nan_out_of_range(check, rig):
    full_run(check, rig, 0.1)
    nan = struct.unpack("<f", b"\x00\x00\xc0\x7f")[0]
    n_nan = n_oor_cmd = n_oor_drive = n_oor_sample = 0
    for k in range(10):
        # non-finite arguments: an InjectFault drop with p = NaN, a rotation of +inf
        p = bytearray(20)
        struct.pack_into("<BBBx3f", p, 0, k, CMD["InjectFault"], 1, nan, 0.0, 0.0)
        rig.raw(0x050, seal(p))
        p = bytearray(20)
        struct.pack_into("<BBBx3f", p, 0, k, CMD["SetRotationProfile"], 0, math.inf, 0.0, 0.0)
        rig.raw(0x050, seal(p))
        n_nan += 2
        # unknown command code
        p = bytearray(20)
        struct.pack_into("<BBBx3f", p, 0, k, 99, 0, 0.0, 0.0, 0.0)
        rig.raw(0x050, seal(p))
        n_oor_cmd += 1
        # a drive beyond the bus range (60 V) and one with an unknown mode, to the emulator
        d = bytearray(rig.drives[-1][2])
        struct.pack_into("<i", d, 8, 60_000_000)
        rig.raw(0x110, seal(d), to=(1,))
        d = bytearray(rig.drives[-1][2])
        d[4] = 9
        rig.raw(0x110, seal(d), to=(1,))
        n_oor_drive += 2
        # a sample whose deflection is beyond the gap, numbered as the next one
        s = bytearray(rig.last_sample)
        struct.pack_into("<H", s, 0, (struct.unpack_from("<H", s, 0)[0] + 1) & 0xFFFF)
        struct.pack_into("<i", s, 12, 2_000_000_000)  # x1: 2000 fF
        for j in range(1, 8):
            struct.pack_into("<i", s, 12 + 4 * j, 0)
        rig.raw(0x120, seal(s), to=(0,))
        n_oor_sample += 1
        rig.pump(0.01)
    rig.pump(0.2)
    check(rig.state == "OPERATE", f"still OPERATE (state {rig.state})")
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(c["bad_by_status"]["NonFinite"] == n_nan, f"runner NonFinite {c['bad_by_status']['NonFinite']} == {n_nan}")
    check(ej["bad_frames"]["NonFinite"] == n_nan, f"emulator NonFinite {ej['bad_frames']['NonFinite']} == {n_nan}")
    check(c["bad_by_status"]["OutOfRange"] == n_oor_cmd + n_oor_sample,
          f"runner OutOfRange {c['bad_by_status']['OutOfRange']} == {n_oor_cmd} commands + {n_oor_sample} samples")
    check(ej["bad_frames"]["OutOfRange"] == n_oor_cmd + n_oor_drive,
          f"emulator OutOfRange {ej['bad_frames']['OutOfRange']} == {n_oor_cmd} commands + {n_oor_drive} drives")
    check(ej["faults_injected"]["commands"] == 0 and ej["commands"]["rejected"] == 0,
          "no non-finite command reached the emulator's command handler")
    check(c["samples_lost"] == 0 and c["sequence_errors"] == 0, "the device's next sample still taken in order")
    nominal_sequence(check, rj)
    safety(check, rig, rj, ej)


def case_voltage_limit(check, rig):
    # [runner] voltage_limit_V = 3 (set in CASES): the deflection needs ~5.4 V and the trim ~12 V
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("StartCalibration")
    check.need(rig.pump(90, lambda: rig.state == "FAULT"), "FAULT")
    check(rig.fault == 2, f"fault code 2 = trim refused (a trim beyond the limit is not applied clipped): {rig.fault}")
    rig.pump(0.3)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(c["voltage_clamps"] > 0, f"runner clamped and counted {c['voltage_clamps']} electrode commands")
    check("trim" not in rj, "no trim applied")
    safety(check, rig, rj, ej, limit=3.0)


def case_trim_margin(check, rig):
    # [runner] trim_margin_N_per_m = 1.0 (set in CASES): more than the 0.92 N/m the optimum leaves
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("StartCalibration")
    check.need(rig.pump(90, lambda: rig.state == "FAULT"), "FAULT")
    check(rig.fault == 2, f"fault code 2 = trim refused: {rig.fault}")
    rig.pump(0.3)
    rc, rj, ej = rig.stop()
    check("trim" not in rj and "identified" in rj, "identified, but no trim applied")
    check(not any(decode_drive(p)[0] == 3 for _, _, p in rig.drives), "never an Operate drive frame")
    safety(check, rig, rj, ej)
    # a margin <= 0 is refused at start, naming the key
    try:
        r = subprocess.run([str(rig.build / "bin" / "gyro-rt"), *rig.config_args("runner.trim_margin_N_per_m=-0.1")],
                           capture_output=True, text=True, timeout=30)
        rc, err = r.returncode, r.stderr.strip()
    except subprocess.TimeoutExpired:
        rc, err = None, "did not exit within 30 s (a hang)"
    check(rc == 2 and "trim_margin_N_per_m" in err,
          f"trim_margin_N_per_m = -0.1 refused at start: exit {rc}, {err!r}")


def case_command_states(check, rig):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("Operate", to=(0,))   # IDLE: refused
    rig.cmd("Rearm", to=(0,))     # not in FAULT: refused
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("CALIBRATE", 10), "CALIBRATE")
    rig.cmd("Operate", to=(0,))   # during CALIBRATE: refused and counted
    rig.cmd("StartCalibration", to=(0,))  # again: refused
    p = command(CMD["Stop"], 200)
    rig.raw(0x051, p, to=(0,))    # a Stop on another ID: not a command
    rig.pump(0.2)
    check(rig.state == "CALIBRATE", f"still CALIBRATE (state {rig.state})")
    check.need(rig.wait_state("OPERATE", 90), "reaches OPERATE on its own")
    rig.cmd("StartCalibration", to=(0,))  # OPERATE: refused
    rig.cmd("Rearm", to=(0,))
    rig.pump(0.2)
    check(rig.state == "OPERATE", "still OPERATE")
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(c["commands_refused"] == 6, f"6 commands refused and counted ({c['commands_refused']})")
    check(c["commands"] == 8, f"8 commands seen by the runner ({c['commands']}: 7 + the Stop)")
    check(c["bad_by_status"]["UnknownId"] == 1, "the Stop on 0x051 counted as an unknown ID")
    nominal_sequence(check, rj)
    check(rc["runner"] == 0, f"runner exit {rc['runner']}")
    safety(check, rig, rj, ej)


def case_error_frames_bus_off(check, rig):
    full_run(check, rig, 0.1)
    for _ in range(5):
        rig.raw(ERR_FLAG | CAN_ERR_PROT, bytes(8), fd=False)  # protocol errors: counted
    rig.pump(0.3)
    check(rig.state == "OPERATE", f"error frames counted, OPERATE goes on (state {rig.state})")
    rig.raw(ERR_FLAG | CAN_ERR_BUSOFF, bytes(8), fd=False)
    check.need(rig.pump(5, lambda: rig.state == "FAULT"), "bus-off: FAULT")
    check(rig.fault == 6, f"fault code 6 = bus-off (got {rig.fault})")
    t_fault = time.time()
    rig.pump(1.0)
    check(rig.state == "FAULT", "latched")
    t_rearm = time.time()
    rig.cmd("Rearm", to=(0,))
    check.need(rig.wait_state("IDLE", 10), "Rearm -> IDLE")
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(c["error_frames"] == 6 and c["bus_off"] == 1, f"runner error frames {c['error_frames']}, bus-off {c['bus_off']}")
    check(c["bad_by_status"]["ErrorFrame"] == 6, f"... in bad frames as ErrorFrame ({c['bad_by_status']['ErrorFrame']})")
    check(ej["bad_frames"]["ErrorFrame"] == 6, f"emulator counted {ej['bad_frames']['ErrorFrame']} error frames")
    check(states_of(rj) == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT", "IDLE"], f"states {states_of(rj)}")
    safety(check, rig, rj, ej, fault_after=(t_fault, t_rearm))


def case_flood_third_node(check, rig):
    rig.start_runner()
    rig.start_emulator()
    check.need(rig.wait_state("IDLE", 20), "runner reports IDLE")
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("CALIBRATE", 10), "CALIBRATE")
    status = bytearray(32)
    status[1] = 4  # another runner's Status frame, saying FAULT: foreign, never ours
    status = seal(status)
    junk = [(0x7FF, bytes(64)), (0x200, status), (0x300, bytes(16))]
    n = 0
    # At least 2 s and at least 30 000 frames: on a loaded machine this script sends slower,
    # and the case is about the runner under a flood, not about how fast we can send one.
    t0 = time.time()
    addr = [("127.0.0.1", rig.ports[0]), ("127.0.0.1", rig.ports[1])]
    dgrams = [datagram(i, cid, data) for i, (cid, data) in enumerate(junk)]
    while time.time() < t0 + 2.0 or (n < 30000 and time.time() < t0 + 20.0):
        for d in dgrams:
            for a in addr:
                rig.me.sendto(d, a)
            n += 1
        if n % 300 == 0:
            rig.pump(0.0)
    dt = time.time() - t0
    print(f"flooded {n} frames to each node in {dt:.1f} s ({n / dt:.0f} frames/s)")
    check.need(rig.wait_state("OPERATE", 120), "reaches OPERATE through the flood")
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    c = counters(rj)
    check(n > 20000, f"{n} frames flooded")
    # The emulator's DeviceTruth frames are foreign to the runner too.
    got = c["bad_by_status"]["UnknownId"] + c["foreign_frames"] - ej.get("truth_frames", 0)
    check(0 < got <= n + 100, f"runner counted {got} of them (unknown IDs + foreign, less the emulator's "
          f"truth frames); the rest lost to its full socket")
    check(c["drive_resends"] >= 0 and c["samples_lost"] == 0, f"retries {c['drive_resends']}, samples lost 0")
    nominal_sequence(check, rj)
    identified_ok(check, rj)
    safety(check, rig, rj, ej)


# ---- front-end mode (docs/frontend.md) ------------------------------------------------
# The same rig with loop.link = "frontend": the emulator plays the front-end board
# (telemetry a tick, the record over ISO-TP), the runner answers with AngleRate and sets
# the board with FeCommand and DcVoltages.  This node parses those frames instead of
# samples and drives.

FE_TELEMETRY, FE_COMMAND, FE_DC, FE_ANGLE_RATE = 0x130, 0x060, 0x140, 0x222
ISOTP_DATA, ISOTP_FC = 0x700, 0x701
FE_CMD = {"SetMode": 1, "SetEnergyLoop": 2, "SetQuadLoop": 3, "SetPll": 4, "SetCaptureTiming": 5,
          "StartCapture": 6, "RequestBlocks": 7}
FE_REFUSED_BIT = 0x0080
FE_SAFE = 0


def fe_command(code, seq=0, arg_u8=0, a=(0.0, 0.0, 0.0)):
    p = bytearray(20)
    struct.pack_into("<BBBx3f", p, 0, seq & 0xFF, code, arg_u8, *a)
    return seal(p)


def dc_voltages(volts, seq=0):
    p = bytearray(48)
    struct.pack_into("<H", p, 0, seq & 0xFFFF)
    for k, v in enumerate(volts):
        struct.pack_into("<i", p, 8 + 4 * k, int(round(v * 1e6)))
    return seal(p)


def crc_ok(p):
    return crc16(p[:-2]) == struct.unpack_from("<H", p, len(p) - 2)[0]


class FeRig(Rig):
    """Rig in front-end mode: telemetry, FeCommands, DcVoltages and AngleRates seen."""

    recv_bytes = 512  # FeTelemetry and DcVoltages are 48-byte FD frames

    def __init__(self, build, src, work, runner=None, emulator=None, extra_sets=()):
        super().__init__(build, src, work, runner, emulator, extra_sets=["loop.link=frontend", *extra_sets])
        self.tms = []        # (time, seq, status bits, mode)
        self.fe_cmds = []    # (time, state when seen, code, arg_u8, (arg0, arg1, arg2))
        self.dcs = []        # (time, state when seen, [V x8])
        self.answers = 0
        self.isotp = 0

    def on_frame(self, now, can_id, data):
        if can_id == FE_TELEMETRY and len(data) == 48 and crc_ok(data):
            seq, status = struct.unpack_from("<HH", data, 0)
            self.tms.append((now, seq, status, data[40]))
            if len(self.tms) > 20000:
                del self.tms[:10000]
        elif can_id == FE_COMMAND and len(data) == 20 and crc_ok(data):
            self.fe_cmds.append((now, self.state, data[1], data[2], struct.unpack_from("<3f", data, 4)))
        elif can_id == FE_DC and len(data) == 48 and crc_ok(data):
            self.dcs.append((now, self.state, [struct.unpack_from("<i", data, 8 + 4 * k)[0] * 1e-6 for k in range(8)]))
        elif can_id == FE_ANGLE_RATE:
            self.answers += 1
        elif can_id in (ISOTP_DATA, ISOTP_FC):
            self.isotp += 1
        else:
            self.on_status(now, can_id, data)

    def start(self):
        """The board first, then the runner: the runner sends its calibration bias once
        (DcVoltages on change), so the board must be on the bus when CALIBRATE begins."""
        self.start_emulator()
        if not self.pump(20, lambda: len(self.tms) > 0):
            raise Fail("no telemetry from the front end within 20 s")
        self.start_runner()
        if not self.wait_state("IDLE", 20):
            raise Fail("runner reports no IDLE within 20 s")

    def safe_commands(self, t0, t1=None):
        """The runner's SetMode Safe FeCommands in [t0, t1)."""
        return [c for c in self.fe_cmds if c[0] >= t0 and (t1 is None or c[0] < t1)
                and c[2] == FE_CMD["SetMode"] and c[3] == FE_SAFE]


def fe_full_run(check, rig, operate_s=0.3):
    try:
        rig.start()
    except Fail as e:
        check.need(False, str(e))
    rig.cmd("StartCalibration")
    check.need(rig.wait_state("OPERATE", 90), f"reaches OPERATE (state {rig.state}, fault {rig.fault})")
    rig.pump(operate_s)


def fe_nominal(check, rj):
    check(states_of(rj) == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "IDLE"],
          f"state sequence {states_of(rj)} (no FAULT; IDLE on Stop)")
    check(rj.get("fault") == "none", f"no fault ({rj.get('fault')})")


def fe_safety(check, rig, rj, ej, fault_after=None):
    """Front-end mode's limits: every DcVoltages within the runner's limit; while FAULT is
    latched (fault_after = (t_fault, t_rearm or None)) the runner sends SetMode Safe, again
    and again, and neither another FeCommand nor a DcVoltages; the board never clamped."""
    vmax = max((max(abs(v) for v in V) for _, _, V in rig.dcs), default=0.0)
    check(len(rig.dcs) > 0 and vmax <= V_LIMIT + 1e-6,
          f"{len(rig.dcs)} DcVoltages frames, every one within the limit: max |V| = {vmax:.4f} V <= {V_LIMIT} V")
    if fault_after is not None:
        t0, t1 = fault_after
        inside = lambda t: t > t0 + 0.1 and (t1 is None or t < t1)  # noqa: E731  (a frame in flight at t0)
        others = [c for c in rig.fe_cmds if inside(c[0]) and not (c[2] == FE_CMD["SetMode"] and c[3] == FE_SAFE)]
        dcs = [d for d in rig.dcs if inside(d[0])]
        safe = [c for c in rig.fe_cmds if inside(c[0]) and c[2] == FE_CMD["SetMode"] and c[3] == FE_SAFE]
        span = ((t1 or time.time()) - t0 - 0.1)
        check(len(safe) >= 0.3 * span / 0.05,
              f"SetMode Safe sent again and again while FAULT is latched ({len(safe)} in {span:.1f} s; "
              f"runner.fe_safe_every_s 0.05)")
        check(not others and not dcs, f"nothing else from the runner while FAULT is latched ({len(others)} "
                                      f"other FeCommands, {len(dcs)} DcVoltages)")
    if ej:
        b = ej.get("board", {})
        check(b.get("voltages_clamped", -1) == 0, f"the board never clamped a voltage ({b.get('voltages_clamped')})")


def case_fe_emulator_killed_operate(check, rig):
    fe_full_run(check, rig)
    t_kill = time.time()
    rig.kill(rig.emu)
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"), "FAULT after the front end died")
    dt = time.time() - t_kill
    check(rig.fault == 1, f"fault code 1 = sample deadline: no telemetry (got {rig.fault})")
    check(RUNNER_DEADLINE_S * 0.9 <= dt <= RUNNER_DEADLINE_S + 2.0,
          f"FAULT {dt:.2f} s after the kill (runner.sample_deadline_s {RUNNER_DEADLINE_S} s)")
    t_fault = time.time()
    rig.pump(1.0)
    check(rig.state == "FAULT" and rig.rt.poll() is None, "FAULT stays latched, the runner alive")
    rig.emu = None
    rc, rj, _ = rig.stop()
    check(rc["runner"] == 3, f"runner exits 3 (fault latched at Stop): {rc['runner']}")
    check(states_of(rj)[:5] == ["IDLE", "CALIBRATE", "TRIM", "OPERATE", "FAULT"], f"states {states_of(rj)}")
    check(rj.get("fault") == "sample deadline", f"fault {rj.get('fault')}")
    fe_safety(check, rig, rj, {}, fault_after=(t_fault, None))


def case_fe_silence_beyond_deadline(check, rig):
    fe_full_run(check, rig, 0.2)
    rig.inject(4, 0.0, RUNNER_DEADLINE_S + 1.0)  # the telemetry silenced, the board alive
    check.need(rig.pump(RUNNER_DEADLINE_S + 5, lambda: rig.state == "FAULT"), "a silence longer than the deadline: FAULT")
    check(rig.fault == 1, f"fault code 1 (got {rig.fault})")
    t_fault = time.time()
    rig.pump(2.5)
    check(rig.state == "FAULT", "FAULT stays latched when the telemetry comes back")
    back = [m for t, _, _, m in rig.tms if t > t_fault + 1.5]
    check(back and all(m == FE_SAFE for m in back[-20:]),
          f"the board took the runner's SetMode Safe: its telemetry says mode Safe ({back[-1:]})")
    t_rearm = rearm_and_operate(check, rig)
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    check(ej.get("faults_injected", {}).get("silenced", 0) > 0,
          f"the board swallowed {ej.get('faults_injected', {}).get('silenced')} telemetry frames")
    check(states_of(rj)[3:8] == ["OPERATE", "FAULT", "IDLE", "CALIBRATE", "TRIM"], f"states {states_of(rj)}")
    check(rc == {"runner": 0, "emulator": 0}, f"both exit 0 after the re-arm: {rc}")
    fe_safety(check, rig, rj, ej, fault_after=(t_fault, t_rearm))


def inject_segment_faults(rig, p):
    for kind in (6, 7, 8, 9):  # drop, reorder, duplicate, corrupt the record's ISO-TP segments
        rig.inject(kind, p)


def segment_counts(ej):
    f = ej.get("faults_injected", {})
    return {k: f.get("segments_" + k, 0) for k in ("dropped", "reordered", "duplicated", "corrupted")}


def case_fe_segments_once(check, rig):
    try:
        rig.start()
    except Fail as e:
        check.need(False, str(e))
    inject_segment_faults(rig, 0.04)
    rig.pump(0.2)
    rig.cmd("StartCalibration")
    # The faults last the first pass of the first record: cleared when the runner asks
    # for its missing blocks.
    asked = rig.pump(60, lambda: any(c[2] == FE_CMD["RequestBlocks"] for c in rig.fe_cmds))
    rig.inject(0)
    check.need(asked, f"the runner asks for the broken blocks again (RequestBlocks) (state {rig.state})")
    check.need(rig.wait_state("OPERATE", 90), f"calibrates and operates after the re-sent blocks "
                                              f"(state {rig.state}, fault {rig.fault})")
    rig.pump(0.2)
    rc, rj, ej = rig.stop()
    seg = segment_counts(ej)
    check(all(v > 0 for v in seg.values()), f"the board broke segments of every kind: {seg}")
    fe = rj.get("frontend", {})
    n = fe.get("counters", {})
    rec = ej.get("record", {})
    check(n.get("block_requests", 0) >= 1 and rec.get("blocks_resent", 0) > 0,
          f"RequestBlocks sent {n.get('block_requests')}, blocks re-sent {rec.get('blocks_resent')}")
    ch = fe.get("record_channel", {})
    check(ch.get("receive_errors", 0) > 0, f"the runner's ISO-TP receiver saw broken messages "
                                           f"({ch.get('receive_errors')}, wrong sequence {ch.get('rx_wrong_sequence')})")
    fe_nominal(check, rj)
    identified_ok(check, rj)
    check(rc == {"runner": 0, "emulator": 0}, f"exit codes {rc}")
    fe_safety(check, rig, rj, ej)


def segments_persist(check, rig, kinds, p, reason):
    try:
        rig.start()
    except Fail as e:
        check.need(False, str(e))
    for kind in kinds:
        rig.inject(kind, p)
    rig.pump(0.2)
    rig.cmd("StartCalibration")
    check.need(rig.pump(120, lambda: rig.state == "FAULT"), f"FAULT when the segments stay broken (state {rig.state})")
    check(rig.fault == 7, f"fault code 7 = transfer failed (got {rig.fault})")
    t_fault = time.time()
    rig.pump(1.0)
    check(rig.state == "FAULT", "latched")
    rc, rj, ej = rig.stop()
    err = (rig.work / ("runner%d.err" % rig.n_rt)).read_text()
    m = re.search(r"gyro-rt: fault: (record \d+: block \d+ of \d+ missing after 3 requests \(([^)]*)\).*)", err)
    check(m is not None, f"gyro-rt's stderr names the reason: {err.strip().splitlines()[-1:]}")
    if m:
        check(re.fullmatch(reason, m.group(2)) is not None, f"the reason is {m.group(2)!r} (expected {reason!r})")
        check(rj.get("frontend", {}).get("fault_reason") == m.group(1), "the JSON has the same reason")
    check(rj.get("fault") == "record transfer failed", f"fault {rj.get('fault')}")
    check("trim" not in rj and "identified" not in rj, "nothing identified, no trim applied")
    seg = segment_counts(ej)
    check(sum(seg.values()) > 0, f"segments broken: {seg}")
    fe_safety(check, rig, rj, ej, fault_after=(t_fault, None))


def case_fe_segments_persist(check, rig):
    segments_persist(check, rig, (6, 7, 8, 9), 0.15, r"not received; last link error: .+|CRC mismatch")


def case_fe_segments_corrupt_persist(check, rig):
    # a byte after each segment's first flipped: the messages complete, their CRC-32 fails
    segments_persist(check, rig, (9,), 0.5, r"CRC mismatch")


def case_fe_budget_refused(check, rig):
    # frontend.loop_rate_Hz = 4000 (set in CASES): the telemetry and the answers alone
    # take 84 % of a 1/5 Mbit/s bus, beyond bus.max_load = 0.5.
    rig.start_runner()
    try:
        rig.rt.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pass  # check_exits reports the hang
    err = (rig.work / "runner1.err").read_text()
    m = re.search(r"bus load \(worst case, 1 Mbit/s / 5 Mbit/s\): operate ([0-9.]+) %, transfer ([0-9.]+) % "
                  r"\(limit 50 %\): above bus.max_load", err)
    check(m is not None, f"gyro-rt refuses at start naming the numbers: {err.strip().splitlines()[-1:]}")
    if m:
        sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools" / "diag"))
        import busload  # the kernel's frame lengths, written apart from the C++
        wire = lambda n: (lambda b: b[0] / 1e6 + b[1] / 5e6)(busload.frame_bits(True, False, n, True))  # noqa: E731
        rate = 4000.0
        want = rate * (wire(48) + wire(16)) + rate / 2000 * wire(32) + rate / 200 * wire(32) + 100 * wire(20) + 50 * wire(48)
        got = float(m.group(1)) / 100
        check(abs(got - want) < 0.001, f"operate {100 * got:.1f} % = telemetry and AngleRate at 4 kHz, Status, "
                                       f"DeviceTruth every 200 ticks, a re-trim's DcVoltages and two FeCommands at "
                                       f"50 Hz: {100 * want:.2f} %")
    check("gyro-rt: error:" in err, "stated as an error")
    check(not rig.rt_json.exists(), "no JSON: nothing ran")


def case_fe_bad_frames_third_node(check, rig):
    fe_full_run(check, rig, 0.1)
    nan = struct.unpack("<f", b"\x00\x00\xc0\x7f")[0]
    n = 20
    refused0 = sum(1 for _, _, s, _ in rig.tms if s & FE_REFUSED_BIT)
    for k in range(n):
        p = bytearray(fe_command(FE_CMD["SetMode"], k, FE_SAFE))
        p[18] ^= 0x5A                                                    # a SetMode Safe with a bad check
        rig.raw(FE_COMMAND, bytes(p))
        rig.raw(FE_COMMAND, fe_command(99, k))                           # an unknown code
        rig.raw(FE_COMMAND, fe_command(FE_CMD["SetEnergyLoop"], k, 0, (nan, 1.0, 1.0)))  # non-finite
        rig.raw(FE_COMMAND, fe_command(FE_CMD["SetEnergyLoop"], k, 0, (1.0, 1.0, 1.0)))  # a_ref 1 m: the board refuses
        rig.raw(FE_COMMAND, seal(bytearray(fe_command(FE_CMD["SetMode"], k, FE_SAFE)[:12])))  # 12 bytes
        p = bytearray(dc_voltages([0.0] * 8, k))
        p[46] ^= 0x5A                                                    # all 0 V with a bad check
        rig.raw(FE_DC, bytes(p))
        rig.raw(FE_DC, dc_voltages([60.0] + [0.0] * 7, k))               # beyond bus.voltage_limit_V (50 V)
        rig.raw(FE_DC, dc_voltages([30.0] + [0.0] * 7, k))               # beyond the board's 20 V: refused
        rig.pump(0.01)
    rig.pump(0.3)
    check(rig.state == "OPERATE", f"still OPERATE (state {rig.state})")
    modes = [m for _, _, _, m in rig.tms[-20:]]
    check(modes and all(m == 2 for m in modes), f"the board still runs (telemetry mode Run): {modes[-3:]}")
    refused = sum(1 for _, _, s, _ in rig.tms if s & FE_REFUSED_BIT) - refused0
    check(refused > 0, f"telemetry reports the refusals (status bit 0x0080 in {refused} frames)")
    rc, rj, ej = rig.stop()
    eb, st = ej.get("bad_frames", {}), ej.get("settings", {})
    check(eb.get("BadCheck") == 2 * n and eb.get("OutOfRange") == 2 * n and eb.get("NonFinite") == n
          and eb.get("WrongLength") == n,
          f"the board counted BadCheck {eb.get('BadCheck')} (2x{n}), OutOfRange {eb.get('OutOfRange')} (2x{n}), "
          f"NonFinite {eb.get('NonFinite')} ({n}), WrongLength {eb.get('WrongLength')} ({n})")
    check(st.get("fe_commands_refused") == 3 * n and st.get("dc_refused") == 2 * n,
          f"refused FeCommands {st.get('fe_commands_refused')} (3x{n}), DcVoltages {st.get('dc_refused')} (2x{n})")
    rb = counters(rj).get("bad_by_status", {})
    check(rb.get("BadCheck") == 2 * n and rb.get("OutOfRange") == 2 * n and rb.get("NonFinite") == n
          and rb.get("WrongLength") == n,
          f"the runner counted them too: BadCheck {rb.get('BadCheck')}, OutOfRange {rb.get('OutOfRange')}, "
          f"NonFinite {rb.get('NonFinite')}, WrongLength {rb.get('WrongLength')}")
    check(counters(rj).get("foreign_frames", 0) >= 2 * n, f"and the well-formed ones as foreign "
                                                          f"({counters(rj).get('foreign_frames')} >= {2 * n})")
    check(rj.get("frontend", {}).get("counters", {}).get("refused_ticks", 0) > 0,
          f"the runner saw the refused ticks ({rj.get('frontend', {}).get('counters', {}).get('refused_ticks')})")
    fe_nominal(check, rj)
    check(rc == {"runner": 0, "emulator": 0}, f"no crash: both exit 0 ({rc})")
    fe_safety(check, rig, rj, ej)


FE_CASES = {
    "fe_emulator_killed_operate": (case_fe_emulator_killed_operate, {}),
    "fe_silence_beyond_deadline": (case_fe_silence_beyond_deadline, {}),
    "fe_segments_once": (case_fe_segments_once, {}),
    "fe_segments_persist": (case_fe_segments_persist, {}),
    "fe_segments_corrupt_persist": (case_fe_segments_corrupt_persist, {}),
    "fe_budget_refused": (case_fe_budget_refused, {}, {}, ["frontend.loop_rate_Hz=4000"]),
    "fe_bad_frames_third_node": (case_fe_bad_frames_third_node, {}),
}


CASES = {
    "emulator_killed_operate": (case_emulator_killed_operate, {}),
    "emulator_killed_calibrate": (case_emulator_killed_calibrate, {}),
    "emulator_restarted": (case_emulator_restarted, {}),
    "runner_killed": (case_runner_killed, {}),
    "drop_1pct": (case_drop_1pct, {}),
    "drop_10pct": (case_drop_10pct, {}),
    # 100 retries of 5 ms: 0.5 s, and more on a loaded machine; deadlines well above that
    "drop_burst_100": (case_drop_burst_100, {"sample_deadline_s": 3.0}, {"deadline_s": 4.0}),
    "silence_beyond_deadline": (case_silence_beyond_deadline, {}),
    "delayed": (case_delayed, {}),
    "duplicate_reorder": (case_duplicate_reorder, {}),
    "corrupted": (case_corrupted, {}),
    "wrong_length": (case_wrong_length, {}),
    "unknown_ids": (case_unknown_ids, {}),
    "nan_out_of_range": (case_nan_out_of_range, {}),
    "voltage_limit": (case_voltage_limit, {"voltage_limit_V": 3.0}),
    "trim_margin": (case_trim_margin, {"trim_margin_N_per_m": 1.0}),
    "command_states": (case_command_states, {}),
    "error_frames_bus_off": (case_error_frames_bus_off, {}),
    "flood_third_node": (case_flood_third_node, {}),
    **FE_CASES,
}


# The exit codes of each case's last runner and emulator (0 unless listed): gyro-rt exits
# 3 when a fault is still latched at the Stop.  A process the case killed: -SIGKILL.
EXIT_CODES = {
    "emulator_killed_operate": {"runner": 3},
    "delayed": {"runner": 3},
    "voltage_limit": {"runner": 3},
    "trim_margin": {"runner": 3},
    "fe_emulator_killed_operate": {"runner": 3},
    "fe_segments_persist": {"runner": 3},
    "fe_segments_corrupt_persist": {"runner": 3},
    "fe_budget_refused": {"runner": 2},
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("src")
    ap.add_argument("--case")
    ap.add_argument("--out")
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args()
    if a.list:
        print("\n".join(CASES))
        return 0
    if a.case not in CASES:
        print(f"unknown case {a.case!r}; one of: {', '.join(CASES)}")
        return 2
    fn, runner, *rest = CASES[a.case]
    emulator = rest[0] if rest else None
    extra = rest[1] if len(rest) > 1 else []  # more --set for both processes
    if a.out:
        work = Path(a.out) / a.case
        work.mkdir(parents=True, exist_ok=True)
    else:
        work = Path(tempfile.mkdtemp(prefix="gyro-fault-%s-" % a.case))
    if a.case.startswith("fe_"):
        rig = FeRig(a.build, a.src, work, runner=runner, emulator=emulator, extra_sets=extra)
    else:
        rig = Rig(a.build, a.src, work, runner=runner, emulator=emulator)
    check = Checker()
    t0 = time.time()
    try:
        fn(check, rig)
    except Fail:
        pass
    finally:
        try:
            rig.check_exits(check, EXIT_CODES.get(a.case, {}))
        finally:
            rig.close()
    print(f"case {a.case}: {len(check.fails)} failed, {time.time() - t0:.1f} s (logs in {work})")
    return 1 if check.fails else 0


if __name__ == "__main__":
    sys.exit(main())
