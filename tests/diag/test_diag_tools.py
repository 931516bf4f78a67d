#!/usr/bin/python3
"""Tests of the scripted diagnostics in tools/diag without a CAN bus.

- frame.py prints the Command frames the C++ codec encodes (byte for byte: against the
  `codec_vectors` program when its path is given, else against frames built by hand from
  the codec.hpp layout in test_dbc.py);
- gyroframes.py decodes the hand-built frames to the expected values;
- decode_candump.py decodes a log of every frame type, counts bad CRCs, wrong lengths,
  unknown IDs, error frames and sequence gaps/duplicates, and stops on malformed logs
  with exit status 2 and a message naming the line;
- busload.py computes the load of a synthetic log as worked out by hand;
- the shell scripts drive `cansend` / `candump` / `isotprecv` correctly (stand-ins on
  PATH record the arguments and play a log or a record's blocks), so their real run on
  vcan0 (the `vcan` tier) only has the kernel left to find out; bad arguments exit 2
  with the usage.

Usage: test_diag_tools.py [CODEC_VECTORS_BINARY]    (or $GYRO_CODEC_VECTORS)
"""

import json
import math
import os
import stat
import struct
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
DIAG = os.path.join(ROOT, "tools", "diag")
sys.path.insert(0, HERE)
sys.path.insert(0, DIAG)
import gyroframes as gf  # noqa: E402
import test_dbc as ref  # noqa: E402  (hand-built frames and expected values)

PY = sys.executable
CODEC_VECTORS = None


def run(args, **kw):
    return subprocess.run(args, capture_output=True, text=True, **kw)


def line(t_us, ident, data: bytes, fd=True, iface="vcan0"):
    sep = "##1" if fd else "#"
    return f"({t_us // 1000000}.{t_us % 1000000:06d}) {iface} {ident}{sep}{data.hex().upper()}"


def hand_log():
    """As codec_vectors prints: the six sample-mode frames, the seven Commands, the five
    front-end frames, the seven FeCommands."""
    ids = {n: fid for n, (fid, _, _) in ref.MESSAGES.items()}
    out = [line(1700000000000000 + 1000 * i, f"{ids[n]:03X}", ref.HAND_BYTES[n])
           for i, n in enumerate(ref.SAMPLE_MODE)]
    for code in range(1, 8):
        out.append(line(1700000000010000 + 1000 * code, "050",
                        gf.encode_command(code, seq=code)))
    out += [line(1700000000020000 + 1000 * i, f"{ids[n]:03X}", ref.HAND_BYTES[n])
            for i, n in enumerate(ref.FRONT_END)]
    for code in range(1, 8):
        out.append(line(1700000000030000 + 1000 * code, "060",
                        gf.encode_fe_command(code, seq=code)))
    return out


def status(seq, state=3):
    return ref.sealed(struct.pack("<BBH6IH", seq, state, 0, seq, 0, 0, 0, 0, 0, 0))


class TestFramePy(unittest.TestCase):
    def frame_py(self, *args):
        r = run([PY, os.path.join(DIAG, "frame.py"), *args])
        self.assertEqual(r.returncode, 0, r.stderr)
        return r.stdout.strip()

    def test_commands_match_codec(self):
        if CODEC_VECTORS:
            lines = run([CODEC_VECTORS], check=True).stdout.splitlines()
            want = [ln.split()[2] for ln in lines]
        else:
            want = [line(0, "050", ref.HAND_BYTES["Command"]).split()[2]]
            want += [None] * 6
        got = self.frame_py("set-rotation-profile", "--seq", "0", "--arg-u8", "1",
                            "--args", "0.5", "-1.25", "100")
        self.assertEqual(got, want[0])
        if CODEC_VECTORS:
            for code in range(1, 8):
                self.assertEqual(self.frame_py(str(code), "--seq", str(code)),
                                 want[5 + code], f"code {code}")
            names = ["start-calibration", "operate", "rearm", "stop",
                     "SetRotationProfile", "add_perturbation", "inject-fault"]
            for code, n in enumerate(names, 1):
                self.assertEqual(self.frame_py(n, "--seq", str(code)), want[5 + code], n)

    def test_fe_commands_match_codec(self):
        want = [ln.split()[2] for ln in
                (run([CODEC_VECTORS], check=True).stdout.splitlines() if CODEC_VECTORS
                 else hand_log())]
        got = self.frame_py("set-quad-loop", "--seq", "0", "--arg-u8", "1",
                            "--args", "0", "2500", "-1.5e6")
        self.assertEqual(got, want[13])
        names = ["set-mode", "SetEnergyLoop", "set_quad_loop", "set-pll",
                 "set-capture-timing", "start-capture", "request-blocks"]
        for code, n in enumerate(names, 1):
            self.assertEqual(self.frame_py(n, "--seq", str(code)), want[17 + code], n)
            self.assertEqual(self.frame_py(str(code), "--fe", "--seq", str(code)),
                             want[17 + code], code)
        self.assertEqual(self.frame_py("--filter", "FeTelemetry"), "130:7FF")
        self.assertEqual(self.frame_py("--filter", "IsoTpData"), "700:7FF")

    def test_start_calibration_bytes(self):
        got = self.frame_py("start-calibration", "--seq", "42", "--arg-u8", "2")
        ident, data = got.split("##")
        self.assertEqual(ident, "050")
        self.assertEqual(data[0], "1")
        b = bytes.fromhex(data[1:])
        self.assertEqual(len(b), 20)
        self.assertEqual(b[:4], bytes([42, 1, 2, 0]))
        self.assertEqual(b[4:18], bytes(14))
        self.assertEqual(struct.unpack("<H", b[18:])[0], ref.crc16(b[:18]))

    def test_extended_and_config(self):
        with tempfile.TemporaryDirectory() as d:
            cfg = os.path.join(d, "board.toml")
            with open(cfg, "w") as f:
                f.write("[bus]\nextended_ids = true\ncommand_id = 0x18FF0050\n"
                        "status_id = 0x18FF0200\nbrs = false\n")
            self.assertTrue(self.frame_py("stop", "--config", cfg).startswith("18FF0050##0"))
            self.assertEqual(self.frame_py("--filter", "Status", "--config", cfg),
                             "18FF0200:1FFFFFFF")

    def test_bad_arguments(self):
        for args in (["bogus"], ["8"], ["8", "--fe"], ["set-mode", "--args", "inf"],
                     ["stop", "--seq", "256"], ["stop", "--args", "nan"],
                     ["stop", "--args", "1e39"], ["--filter", "Nope"]):
            r = run([PY, os.path.join(DIAG, "frame.py"), *args])
            self.assertEqual(r.returncode, 2, args)
            self.assertIn("frame.py: error:", r.stderr, args)


class TestGyroframes(unittest.TestCase):
    def test_crc(self):
        self.assertEqual(gf.crc16_ccitt(b"123456789"), 0x29B1)

    def test_hand_built_frames(self):
        d = {n: gf.decode(n, b) for n, b in ref.HAND_BYTES.items()}
        self.assertEqual(d["Status"]["state"], "OPERATE")
        self.assertEqual(d["Status"]["periods"], 4000000000)
        self.assertEqual(d["DriveVoltages"]["mode"], "Operate")
        self.assertAlmostEqual(d["DriveVoltages"]["V_y1"], 49.999999, places=9)
        self.assertAlmostEqual(d["CapacitanceSample"]["C_x2"], -1234.567891, places=9)
        self.assertEqual(d["CapacitanceSample"]["device_time_ns"], 0x0123456789ABCDEF)
        self.assertEqual((d["CapacitanceSample"]["stale"],
                          d["CapacitanceSample"]["fault_injected"]), (1, 1))
        self.assertAlmostEqual(d["IdentifiedParams"]["h_rel_pct"], 10.0)
        self.assertAlmostEqual(d["IdentifiedParams"]["alpha_deg"], 10.0, places=4)
        self.assertEqual(d["Command"]["code"], "SetRotationProfile")
        for name, exp in ref.EXPECTED.items():
            for k, v in exp.items():
                if k in d[name] and isinstance(d[name][k], (int, float)):
                    self.assertTrue(ref.close(d[name][k], v), f"{name}.{k}")

    def test_front_end_frames(self):
        d = {n: gf.decode(n, ref.HAND_BYTES[n]) for n in ref.FRONT_END}
        t = d["FeTelemetry"]
        self.assertEqual((t["mode"], t["capture"], t["record_id"]), ("Run", "Record", 7))
        self.assertEqual((t["pll_locked"], t["record_ready"], t["fault_injected"],
                          t["overrange"]), (1, 1, 1, 0))
        cx, sx, cy, sy = (ref.f32(v) for v in ref.FE_FLOATS[:4])
        self.assertAlmostEqual(t["E"], cx * cx + sx * sx + cy * cy + sy * sy, delta=1e-28)
        self.assertAlmostEqual(t["Q"], 2 * (cx * sy - cy * sx), delta=1e-28)
        self.assertAlmostEqual(t["theta_rad"], 0.5 * math.atan2(2 * (cx * cy + sx * sy),
                                                                cx * cx + sx * sx - cy * cy
                                                                - sy * sy), places=12)
        self.assertAlmostEqual(d["DcVoltages"]["V_y2"], -50.0)
        self.assertEqual(d["AngleRate"]["answers_seq"], 0xFFFE)
        self.assertEqual(d["FeCommand"]["code"], "SetQuadLoop")
        self.assertAlmostEqual(d["DeviceTruth"]["ideal_rad"], -3.001, places=6)
        for name in ref.FRONT_END:
            for k, v in ref.EXPECTED[name].items():
                if k in d[name] and isinstance(d[name][k], (int, float)):
                    self.assertTrue(ref.close(d[name][k], v), f"{name}.{k}")
        # a pattern at 30 deg: theta from the averaged variables
        a, th = 1e-7, math.radians(30)
        av = gf.averaged_variables(a * math.cos(th), 0.0, a * math.sin(th), 0.0)
        self.assertAlmostEqual(math.degrees(av["theta_rad"]), 30.0, places=9)
        self.assertAlmostEqual(av["L"], 0.0, delta=1e-30)

    def test_front_end_rejects(self):
        tel = bytearray(ref.HAND_BYTES["FeTelemetry"])
        for off, v, kind in ((40, 4, "OutOfRange"), (41, 6, "OutOfRange")):
            b = bytearray(tel)
            b[off] = v
            with self.assertRaises(gf.DecodeError) as e:
                gf.decode("FeTelemetry", bytes(ref.sealed(bytes(b[:-2]))))
            self.assertEqual(e.exception.kind, kind)
        b = bytearray(tel[:-2])
        struct.pack_into("<f", b, 28, float("inf"))
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("FeTelemetry", ref.sealed(bytes(b)))
        self.assertEqual(e.exception.kind, "NonFinite")
        over = ref.sealed(struct.pack("<H6x8i6x", 1, 0, 0, 0, 0, 0, 0, 0, -50000001))
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("DcVoltages", over)
        self.assertEqual(e.exception.kind, "OutOfRange")
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("AngleRate", ref.HAND_BYTES["AngleRate"][:12])
        self.assertEqual(e.exception.kind, "WrongLength")
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("FeCommand", ref.sealed(struct.pack("<BBBx3fH", 0, 9, 0, 0, 0, 0, 0)))
        self.assertEqual(e.exception.kind, "OutOfRange")

    def test_isotp_pci(self):
        self.assertEqual(gf.isotp_pci(bytes([0x10, 0x0C]) + bytes(62))["length"], 12)
        ff = gf.isotp_pci(bytes([0x18, 0x0C, 0x52]) + bytes(61))
        self.assertEqual((ff["type"], ff["length"], ff["payload"][0]), ("FF", 2060, 0x52))
        self.assertEqual(gf.isotp_pci(bytes([0x10, 0, 0, 0, 0x10, 0]))["length"], 4096)
        self.assertEqual(gf.isotp_pci(bytes([0x25]) + bytes(63))["sn"], 5)
        fc = gf.isotp_pci(bytes([0x30, 0x00, 0xF6]))
        self.assertEqual((fc["type"], fc["bs"], fc["st_min"]), ("FC", 0, 0xF6))
        sf = gf.isotp_pci(bytes([0x00, 3, 1, 2, 3]))
        self.assertEqual((sf["type"], sf["payload"]), ("SF", b"\x01\x02\x03"))
        for bad in (b"", bytes([0x40]), bytes([0x30, 0])):
            with self.assertRaises(gf.DecodeError):
                gf.isotp_pci(bad)

    def test_rejects(self):
        b = bytearray(ref.HAND_BYTES["Status"])
        b[5] ^= 1
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("Status", bytes(b))
        self.assertEqual(e.exception.kind, "BadCheck")
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("Status", ref.HAND_BYTES["Status"][:24])
        self.assertEqual(e.exception.kind, "WrongLength")
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("Status", status(1, state=9))
        self.assertEqual(e.exception.kind, "OutOfRange")
        nan = ref.sealed(struct.pack("<BBH4fH", 1, 1, 0, float("nan"), 1, 1, 1, 0))
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("IdentifiedParams", nan)
        self.assertEqual(e.exception.kind, "NonFinite")
        over = ref.sealed(struct.pack("<HHBxH8i6x", 1, 1, 0, 0, 50000001, 0, 0, 0, 0, 0,
                                      0, 0))
        with self.assertRaises(gf.DecodeError) as e:
            gf.decode("DriveVoltages", over)
        self.assertEqual(e.exception.kind, "OutOfRange")


class TestDecodeCandump(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)

    def decode(self, lines, *args, raw=None):
        path = os.path.join(self.tmp.name, "x.log")
        with open(path, "w") as f:
            f.write(raw if raw is not None else "\n".join(lines) + "\n")
        js = os.path.join(self.tmp.name, "s.json")
        r = run([PY, os.path.join(DIAG, "decode_candump.py"), path, "--json", js, *args])
        summary = None
        if os.path.exists(js) and r.returncode != 2:
            with open(js) as f:
                summary = json.load(f)
        return r, summary

    def test_every_frame_type(self):
        if CODEC_VECTORS:
            lines = run([CODEC_VECTORS], check=True).stdout.splitlines()
        else:
            lines = hand_log()
        r, s = self.decode(lines, "--strict")
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertIn("Status seq=200 state=OPERATE fault_code=42330", r.stdout)
        self.assertIn("code=StartCalibration", r.stdout)
        self.assertIn("C_x1=1234.567891", r.stdout)
        self.assertIn("V_y1=49.999999", r.stdout)
        self.assertEqual(s["counts"], {"Command": 8, "DriveVoltages": 1,
                                       "CapacitanceSample": 1, "Status": 1,
                                       "IdentifiedParams": 1, "AngleOutput": 1,
                                       "FeCommand": 8, "FeTelemetry": 1, "DcVoltages": 1,
                                       "AngleRate": 1, "DeviceTruth": 1})
        self.assertEqual(s["bad_frames"], 0)
        self.assertIn("FeTelemetry seq=65534", r.stdout)
        self.assertIn("mode=Run capture=Record record_id=7", r.stdout)
        self.assertIn("AngleRate seq=77 valid=1 retrim=1 answers_seq=65534", r.stdout)
        self.assertIn("code=RequestBlocks", r.stdout)
        self.assertIn("V_y1=49.999999", r.stdout.split("DcVoltages", 1)[1])
        self.assertEqual(s["sequence"]["Runner/FeCommand"]["in_order"], 7)  # 0, then 1..7

    def test_isotp_frames_are_counted_not_unknown(self):
        lines = [line(1000000, "700", bytes([0x18, 0x0C]) + bytes(62)),
                 line(1000100, "701", bytes([0x30, 0, 0xF6]) + bytes([0xCC] * 5)),
                 line(1000700, "700", bytes([0x21]) + bytes(63)),
                 line(1001300, "700", bytes([0x40]) + bytes(7))]
        r, s = self.decode(lines, "--strict")
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        self.assertEqual(s["isotp"], {"IsoTpData": 3, "IsoTpFlowControl": 1})
        self.assertEqual(s["unknown_ids"], {})
        self.assertIn("IsoTpData type=FF length=2060 len=64", r.stdout)
        self.assertIn("IsoTpFlowControl type=FC fs=0 bs=0 st_min=246 len=8", r.stdout)
        self.assertIn("IsoTpData BAD OutOfRange", r.stdout)
        self.assertIn("ISO-TP frames: IsoTpData 3, IsoTpFlowControl 1", r.stdout)

    def test_bad_frames_are_counted(self):
        bad_crc = bytearray(status(2))
        bad_crc[10] ^= 0x40
        lines = [
            line(1000000, "200", status(1)),
            line(1001000, "200", bytes(bad_crc)),            # BadCheck
            line(1002000, "200", status(4)),                 # gap: 2 (bad) and 3 lost
            line(1003000, "200", status(4)),                 # duplicate
            line(1004000, "200", status(5)[:24]),            # WrongLength (24 bytes)
            line(1005000, "200", status(6)[:8], fd=False),   # classic frame: WrongLength
            line(1006000, "123", b"\x01\x02"),               # unknown ID
            "(1.007000) vcan0 20000080#0000000000000000",    # error frame
            line(1008000, "200", status(3)),                 # out of order
            line(1009000, "200", status(9, state=7)),        # OutOfRange state
            line(1010000, "00000200", status(7)),            # 29-bit: not ours
        ]
        r, s = self.decode(lines)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(s["crc_failures"], 1)
        self.assertEqual(s["bad_by_status"], {"BadCheck": 1, "WrongLength": 2,
                                              "OutOfRange": 1})
        self.assertEqual(s["error_frames"], 1)
        self.assertEqual(s["unknown_ids"], {"0x123": 1, "0x200": 1})
        self.assertEqual(s["sequence"]["Runner/Status"],
                         {"in_order": 0, "gaps": 1, "lost": 2, "duplicates": 1,
                          "out_of_order": 1})
        self.assertIn("BAD BadCheck", r.stdout)
        self.assertIn("[gap of 2]", r.stdout)
        self.assertIn("CRC failures: 1", r.stdout)
        r, _ = self.decode(lines, "--strict")
        self.assertEqual(r.returncode, 1)

    def test_seq_wraps(self):
        lines = [line(1000000 + i, "200", status(s)) for i, s in enumerate((254, 255, 0, 1))]
        r, s = self.decode(lines, "--strict")
        self.assertEqual(r.returncode, 0, r.stdout)
        self.assertEqual(s["sequence"]["Runner/Status"]["in_order"], 3)

    def test_malformed_logs_name_the_line(self):
        good = line(1000000, "200", status(1))
        cases = {
            "garbage": [good, "hello world"],
            "odd hex": [good, good[:-1]],
            "not hex": [good, good[:-2] + "ZZ"],
            "no flags": [good, "(1.000000) vcan0 200##"],
            "bad fd len": [good, "(1.000000) vcan0 200##1" + "00" * 9],
            "classic too long": [good, "(1.000000) vcan0 200#" + "00" * 9],
            "no time": [good, "vcan0 200##1" + status(1).hex()],
            "bad id": [good, "(1.000000) vcan0 2000#00"],
        }
        for why, lines in cases.items():
            r, _ = self.decode(lines)
            self.assertEqual(r.returncode, 2, why)
            self.assertIn("line 2:", r.stderr, why)
            self.assertIn("decode_candump: error:", r.stderr, why)
        r, _ = self.decode(None, raw=good + "\n(1.0000")
        self.assertEqual(r.returncode, 2)
        self.assertIn("line 2: truncated", r.stderr)
        r = run([PY, os.path.join(DIAG, "decode_candump.py"), "/nonexistent/x.log"])
        self.assertEqual(r.returncode, 2)
        self.assertIn("cannot open", r.stderr)

    def test_accepts_candump_variants(self):
        d = status(1).hex().upper()
        lines = ["", f"(1.000000) vcan0 200##1{d} R", f"(1.000100) can0 200##1{d.lower()}",
                 "(1.000200) vcan0 123#11.22.33_3", "(1.000300) vcan0 123#R",
                 f"(1.000400) vcan0 200##5{status(2).hex()} T"]
        r, s = self.decode(lines)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(s["counts"]["Status"], 3)
        self.assertEqual(s["sequence"]["Runner/Status"]["duplicates"], 1)

    def test_stdin(self):
        r = subprocess.run([PY, os.path.join(DIAG, "decode_candump.py"), "-",
                            "--only", "Status", "--fields", "state", "--no-summary"],
                           input="\n".join(hand_log()) + "\n", capture_output=True,
                           text=True)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(r.stdout.split(), ["0.003000", "Status", "state=OPERATE"])


class TestBusload(unittest.TestCase):
    """busload.py on a synthetic log whose load is worked out here by hand from the
    kernel's frame lengths (worst-case stuffing; 1 Mbit/s nominal, 5 Mbit/s data)."""

    # (time, frame) and each frame's wire time:
    #  48-byte FD, BRS: stuff(22 + 384) = 507, + 33 CRC + 9 + 3 = 552 bits; nominal
    #    stuff(17) + 1 + 9 + 3 = 34 bits (34 us), data 518 bits (103.6 us): 137.6 us
    #  8-byte classic: stuff(19 + 64 + 15) = 122, + 10 + 3 = 135 bits: 135 us
    #  16-byte FD without BRS: stuff(22 + 128) = 187, + 28 + 9 + 3 = 227 bits: 227 us
    #  29-bit classic remote frame: stuff(39 + 15) = 67, + 13 = 80 bits: 80 us
    #  an error frame: no wire time
    LOG = [
        "(100.000000) vcan0 130##1" + "00" * 48,
        "(100.002500) vcan0 123#0102030405060708",
        "(100.004000) vcan0 222##0" + "11" * 16,
        "(100.006000) vcan0 18FF0050#R",
        "(100.007000) vcan0 20000080#0000000000000000",
        "(100.009000) vcan0 130##1" + "FF" * 48,
    ]

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)
        self.path = os.path.join(self.tmp.name, "syn.log")
        with open(self.path, "w") as f:
            f.write("\n".join(self.LOG) + "\n")

    def busload(self, *args, rc=0):
        r = run([PY, os.path.join(DIAG, "busload.py"), self.path, "--json", "-", *args])
        self.assertEqual(r.returncode, rc, r.stderr)
        return json.loads(r.stdout) if rc in (0, 1) else r

    def test_hand_computed_load(self):
        r = self.busload("--window-ms", "5", "--from", "0", "--to", "0.010")
        self.assertEqual(r["frames"], 5)
        self.assertEqual(r["error_frames"], 1)
        self.assertEqual(r["bits"], 552 * 2 + 135 + 227 + 80)
        self.assertAlmostEqual(r["wire_s"], (2 * 137.6 + 135 + 227 + 80) * 1e-6, places=12)
        self.assertAlmostEqual(r["load"], 717.2e-6 / 0.010, places=12)
        # windows [0, 5) ms: 137.6 + 135 + 227 us; [5, 10) ms: 80 + 137.6 us
        self.assertEqual([w["frames"] for w in r["windows"]], [3, 2])
        self.assertAlmostEqual(r["windows"][0]["load"], 499.6e-6 / 0.005, places=12)
        self.assertAlmostEqual(r["windows"][1]["load"], 217.6e-6 / 0.005, places=12)
        self.assertAlmostEqual(r["peak_window_load"], 0.09992, places=12)
        self.assertEqual(r["by_id"]["0x130"]["bits"], 1104)
        self.assertAlmostEqual(r["by_id"]["0x18FF0050"]["load"], 80e-6 / 0.010, places=12)

    def test_defaults_window_and_span(self):
        # without --to: first to last frame (9 ms), one 100 ms window
        r = self.busload()
        self.assertAlmostEqual(r["span_s"], 0.009, places=9)
        self.assertAlmostEqual(r["load"], 717.2e-6 / 0.009, places=9)
        self.assertEqual(len(r["windows"]), 1)
        self.assertAlmostEqual(r["windows"][0]["load"], 717.2e-6 / 0.1, places=12)

    def test_time_window_rates_and_stuffing(self):
        # [2, 7) ms: the classic frame, the 16-byte one and the remote frame
        r = self.busload("--from", "0.002", "--to", "0.007", "--window-ms", "1")
        self.assertEqual(r["frames"], 3)
        self.assertAlmostEqual(r["load"], (135 + 227 + 80) * 1e-6 / 0.005, places=12)
        self.assertEqual(len(r["windows"]), 5)
        self.assertEqual([w["frames"] for w in r["windows"]], [1, 0, 1, 0, 1])
        # at 500 kbit/s / 2 Mbit/s: the 48-byte frame takes 68 + 259 us
        r = self.busload("--nominal-bps", "500e3", "--data-bps", "2e6", "--to", "0.001")
        self.assertAlmostEqual(r["wire_s"], 34 / 500e3 + 518 / 2e6, places=12)
        # no stuffing: 22 + 384 + 33 + 9 + 3 = 451 bits for 48 bytes
        r = self.busload("--no-stuffing", "--to", "0.001")
        self.assertEqual(r["bits"], 451)

    def test_max_load_and_text(self):
        self.busload("--to", "0.010", "--max-load", "0.05", rc=1)
        self.busload("--to", "0.010", "--max-load", "0.08", rc=0)
        r = run([PY, os.path.join(DIAG, "busload.py"), self.path, "--to", "0.010"])
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn("bus load: 7.17 % over 0.010000 s", r.stdout)
        self.assertIn("0x18FF0050", r.stdout)

    def test_bad_input(self):
        with open(self.path, "a") as f:
            f.write("(100.010000) vcan0 130##1" + "00" * 9 + "\n")
        r = self.busload(rc=2)
        self.assertIn("line 7:", r.stderr)
        self.assertIn("busload: error:", r.stderr)
        r = run([PY, os.path.join(DIAG, "busload.py"), "/nonexistent.log"])
        self.assertEqual(r.returncode, 2)
        r = run([PY, os.path.join(DIAG, "busload.py"), self.path, "--from", "1", "--to", "1"])
        self.assertEqual(r.returncode, 2)


STUB_CANSEND = """#!/bin/sh
printf '%s\\n' "$*" >>"$STUB_OUT/cansend.args"
case "$2" in 060##1??07*) touch "$STUB_OUT/requested" ;; esac
"""
# isotprecv: prints the blocks of $STUB_BLOCKS (and, with $STUB_TAIL1, a line that
# arrives in two parts 1.5 s apart: longer than capture.py's 1 s wait for a block), then,
# once a RequestBlocks was sent, those of $STUB_BLOCKS2, then waits to be ended (as
# isotprecv -l does).
STUB_ISOTPRECV = """#!/bin/sh
printf '%s\\n' "$*" >>"$STUB_OUT/isotprecv.args"
cat "$STUB_BLOCKS"
if [ -n "$STUB_TAIL1" ]; then cat "$STUB_TAIL1"; sleep 1.5; cat "$STUB_TAIL2"; fi
i=0
while [ $i -lt 100 ]; do
    if [ -e "$STUB_OUT/requested" ]; then cat "$STUB_BLOCKS2"; break; fi
    sleep 0.05
    i=$((i + 1))
done
exec sleep 60
"""


def record_blocks(record_id, samples, rate_Hz=200000.0, per_block=4, t_ns=123456789):
    """The blocks of a record (docs/frontend.md §6) as isotprecv prints them."""
    import zlib
    header = struct.pack("<IIdQff", 0x43525947, len(samples), rate_Hz, t_ns, 1e-9, -2e-9)
    chunks = [header] + [b"".join(struct.pack("<2f", *xy) for xy in samples[k:k + per_block])
                         for k in range(0, len(samples), per_block)]
    out = []
    for k, c in enumerate(chunks):
        b = struct.pack("<BBHHH", 0x52, record_id, k, len(chunks), len(c)) + c
        b += struct.pack("<I", zlib.crc32(b))
        out.append(" ".join(f"{x:02X}" for x in b))
    return out
STUB_CANDUMP = """#!/bin/sh
printf '%s\\n' "$*" >>"$STUB_OUT/candump.args"
cat "$STUB_LOG"
"""


class TestScripts(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)
        d = self.tmp.name
        self.bin = os.path.join(d, "bin")
        os.mkdir(self.bin)
        for name, text in (("cansend", STUB_CANSEND), ("candump", STUB_CANDUMP),
                           ("isotprecv", STUB_ISOTPRECV)):
            p = os.path.join(self.bin, name)
            with open(p, "w") as f:
                f.write(text)
            os.chmod(p, os.stat(p).st_mode | stat.S_IEXEC)
        self.log = os.path.join(d, "play.log")
        status_lines = [line(1000000 + 1000 * i, "200", status(i, state=st))
                        for i, st in enumerate((0, 0, 1, 1, 2, 3, 3, 4))]
        with open(self.log, "w") as f:
            f.write("\n".join(hand_log() + status_lines) + "\n")
        self.env = dict(os.environ, PATH=self.bin + os.pathsep + os.environ["PATH"],
                        STUB_OUT=d, STUB_LOG=self.log, GYRO_DIAG_STATE=d, PYTHON=PY)
        self.env.pop("SEQ", None)
        self.env.pop("GYRO_CONFIG", None)

    def script(self, name, *args, rc=0):
        r = run(["bash", os.path.join(DIAG, name), *args], env=self.env)
        self.assertEqual(r.returncode, rc, f"{name}: {r.stdout}{r.stderr}")
        return r

    def args_of(self, tool):
        with open(os.path.join(self.tmp.name, tool + ".args")) as f:
            return [ln.split() for ln in f.read().splitlines()]

    def test_commands(self):
        self.script("start-calibration.sh", "vcan0", "1")
        self.script("operate.sh")
        self.script("rearm.sh", "can1")
        self.script("stop.sh", "vcan0")
        sent = self.args_of("cansend")
        self.assertEqual([a[0] for a in sent], ["vcan0", "vcan0", "can1", "vcan0"])
        decoded = []
        for _, frame in sent:
            ident, data = frame.split("##")
            self.assertEqual(ident, "050")
            decoded.append(gf.decode("Command", bytes.fromhex(data[1:])))
        self.assertEqual([d["code"] for d in decoded],
                         ["StartCalibration", "Operate", "Rearm", "Stop"])
        self.assertEqual(decoded[0]["arg_u8"], 1)
        # per-interface counters: vcan0 0, 1, 2; can1 0
        self.assertEqual([d["seq"] for d in decoded], [0, 1, 0, 2])
        self.script("start-calibration.sh", "vcan0", "7", rc=2)

    def test_help(self):
        for s in ("start-calibration.sh", "operate.sh", "rearm.sh", "stop.sh",
                  "watch-state.sh", "read-params.sh", "read-angle.sh", "record.sh",
                  "decode.sh", "watch-frontend.sh", "set-loop-gain.sh", "bus-load.sh",
                  "capture.sh"):
            r = run(["bash", os.path.join(DIAG, s), "--help"], env=self.env)
            self.assertIn("Usage: " + s, r.stdout, s)

    def usage_error(self, name, *args):
        r = self.script(name, *args, rc=2)
        self.assertIn("Usage: " + name, r.stdout + r.stderr, args)

    def test_set_loop_gain(self):
        self.script("set-loop-gain.sh", "vcan0", "energy", "2.5e6", "1.25e9", "1e-7")
        self.script("set-loop-gain.sh", "vcan0", "quad", "3e4", "-1.5e6")
        self.script("start-calibration.sh", "vcan0")  # a Command: its own counter
        self.script("set-loop-gain.sh", "can1", "quad", "0", "0")
        sent = self.args_of("cansend")
        self.assertEqual([a[0] for a in sent], ["vcan0", "vcan0", "vcan0", "can1"])
        self.assertEqual([a[1][:3] for a in sent], ["060", "060", "050", "060"])
        d = [gf.decode("FeCommand", bytes.fromhex(a[1].split("##")[1][1:]))
             for a in sent if a[1].startswith("060")]
        self.assertEqual([x["code"] for x in d], ["SetEnergyLoop", "SetQuadLoop", "SetQuadLoop"])
        self.assertEqual([x["seq"] for x in d], [0, 1, 0])
        self.assertEqual((ref.f32(1e-7), 2.5e6, 1.25e9), (d[0]["arg0"], d[0]["arg1"], d[0]["arg2"]))
        self.assertEqual((d[1]["arg_u8"], d[1]["arg0"], d[1]["arg1"], d[1]["arg2"]),
                         (1, 0.0, 3e4, -1.5e6))
        for args in ((), ("vcan0",), ("vcan0", "energy", "1", "2"), ("vcan0", "quad", "1"),
                     ("vcan0", "quad", "1", "2", "3"), ("vcan0", "speed", "1", "2")):
            self.usage_error("set-loop-gain.sh", *args)
        for args in (("vcan0", "quad", "1", "x"), ("vcan0", "energy", "1", "2", "nan"),
                     ("vcan0", "quad", "1e39", "1")):
            r = self.script("set-loop-gain.sh", *args, rc=2)
            self.assertIn("error:", r.stderr, args)

    def test_watch_frontend(self):
        r = self.script("watch-frontend.sh", "-n", "3", "vcan2")
        self.assertEqual(self.args_of("candump")[0], ["-L", "-n", "3", "vcan2,130:7FF"])
        out = [ln for ln in r.stdout.splitlines() if "FeTelemetry" in ln]
        self.assertEqual(len(out), 1, r.stdout)
        fields = dict(kv.split("=") for kv in out[0].split()[2:])
        self.assertEqual(list(fields), ["mode", "capture", "E", "Q", "theta_deg", "omega_rad_s"])
        self.assertEqual(fields["mode"], "Run")
        self.assertAlmostEqual(float(fields["theta_deg"]), 18.876196, places=5)
        self.assertAlmostEqual(float(fields["omega_rad_s"]), 61512.5)
        self.usage_error("watch-frontend.sh", "-x")
        self.usage_error("watch-frontend.sh", "vcan0", "vcan1")

    def test_bus_load(self):
        path = os.path.join(self.tmp.name, "syn.log")
        with open(path, "w") as f:
            f.write("\n".join(TestBusload.LOG) + "\n")
        r = self.script("bus-load.sh", path, "--to", "0.010", "--window-ms", "5")
        self.assertIn("bus load: 7.17 % over 0.010000 s", r.stdout)
        self.assertIn("peak 5 ms window: 9.99 %", r.stdout)
        self.script("bus-load.sh", path, "--to", "0.010", "--max-load", "0.07", rc=1)
        self.usage_error("bus-load.sh")
        self.script("bus-load.sh", os.path.join(self.tmp.name, "none.log"), rc=2)

    def capture_env(self, first, second=()):
        for name, lines in (("blocks1", first), ("blocks2", second)):
            with open(os.path.join(self.tmp.name, name), "w") as f:
                f.write("".join(ln + "\n" for ln in lines))
        env = dict(self.env, STUB_BLOCKS=os.path.join(self.tmp.name, "blocks1"),
                   STUB_BLOCKS2=os.path.join(self.tmp.name, "blocks2"))
        return env

    def capture(self, env, *args, rc=0):
        r = run(["bash", os.path.join(DIAG, "capture.sh"), *args], env=env, timeout=60)
        self.assertEqual(r.returncode, rc, r.stdout + r.stderr)
        return r

    def test_capture_writes_the_record(self):
        samples = [(1e-7 * k, -2e-8 * k) for k in range(10)]
        blocks = record_blocks(5, samples)
        other = record_blocks(4, samples)[1]  # another record's block: dropped
        env = self.capture_env([blocks[0], other] + blocks[1:])
        out = os.path.join(self.tmp.name, "rec.csv")
        r = self.capture(env, "-v", "2.5", "-a", "-0.5", "-r", "0.01", "vcan0", "5", out)
        self.assertIn("10 samples at 200000 Hz in 4 blocks", r.stderr)
        self.assertIn("dropped a block: block 1: record 4, not 5", r.stderr)
        self.assertEqual(self.args_of("isotprecv")[0],
                         ["-s", "701", "-d", "700", "-l", "-L", "72:64:1", "-m", "F6", "vcan0"])
        sent = self.args_of("cansend")
        self.assertEqual(len(sent), 1)
        c = gf.decode("FeCommand", bytes.fromhex(sent[0][1].split("##")[1][1:]))
        self.assertEqual((c["code"], c["arg_u8"], c["seq"]), ("StartCapture", 5, 0))
        self.assertEqual((c["arg0"], c["arg1"], c["arg2"]), (2.5, -0.5, ref.f32(0.01)))
        with open(out) as f:
            text = f.read().splitlines()
        self.assertIn("# samples=10", text)
        self.assertIn("# release_time_ns=123456789", text)
        rows = text[text.index("t_s,x_m,y_m") + 1:]
        self.assertEqual(len(rows), 10)
        t, x, y = (float(v) for v in rows[3].split(","))
        self.assertAlmostEqual(t, 3 / 200000.0, places=12)
        self.assertAlmostEqual(x, ref.f32(3e-7), delta=1e-15)
        self.assertAlmostEqual(y, ref.f32(-6e-8), delta=1e-15)
        # the next FeCommand continues the counter
        self.script("set-loop-gain.sh", "vcan0", "quad", "1", "1")
        last = self.args_of("cansend")[-1][1]
        self.assertEqual(gf.decode("FeCommand", bytes.fromhex(last.split("##")[1][1:]))["seq"], 1)

    def test_capture_asks_again_for_a_bad_block(self):
        samples = [(1e-9 * k, 0.0) for k in range(10)]
        blocks = record_blocks(9, samples)
        bad = blocks[2][:-2] + ("00" if blocks[2][-2:] != "00" else "01")  # CRC-32 broken
        env = self.capture_env([blocks[0], blocks[1], bad, blocks[3]], [blocks[2]])
        out = os.path.join(self.tmp.name, "rec.csv")
        r = self.capture(env, "vcan0", "9", out)
        self.assertIn("block 2: CRC-32 mismatch", r.stderr)
        sent = [gf.decode("FeCommand", bytes.fromhex(a[1].split("##")[1][1:]))
                for a in self.args_of("cansend")]
        self.assertEqual([c["code"] for c in sent], ["StartCapture", "RequestBlocks"])
        self.assertEqual((sent[1]["arg_u8"], sent[1]["arg0"], sent[1]["arg1"]), (9, 2.0, 1.0))
        self.assertTrue(os.path.exists(out))

    def test_capture_joins_a_block_split_across_a_wait(self):
        # A block's line half delivered when the wait for it ends: capture.py asks for it
        # again, and the rest of the line that comes next completes it (it is not parsed
        # alone as a block: "tag 0x.., not 'R'", as a slow front end once showed).
        samples = [(1e-9 * k, 2e-9 * k) for k in range(10)]
        blocks = record_blocks(6, samples)
        last = blocks[-1]
        env = self.capture_env(blocks[:-1])
        tails = []
        for name, text in (("tail1", last[:len(last) // 2]), ("tail2", last[len(last) // 2:] + "\n")):
            tails.append(os.path.join(self.tmp.name, name))
            with open(tails[-1], "w") as f:
                f.write(text)
        env.update(STUB_TAIL1=tails[0], STUB_TAIL2=tails[1])
        out = os.path.join(self.tmp.name, "rec.csv")
        r = self.capture(env, "vcan0", "6", out)
        self.assertNotIn("dropped a block", r.stderr)
        self.assertIn("10 samples at 200000 Hz in 4 blocks", r.stderr)
        self.assertTrue(os.path.exists(out))

    def test_capture_fails_naming_the_missing_blocks(self):
        blocks = record_blocks(3, [(0.0, 0.0)] * 20)  # 6 blocks
        env = self.capture_env([blocks[0], blocks[1], blocks[3], blocks[5]])
        out = os.path.join(self.tmp.name, "rec.csv")
        r = self.capture(env, "vcan0", "3", out, rc=1)
        self.assertIn("record 3: 2 of 6 blocks missing after 3 requests: 2 4", r.stderr)
        self.assertFalse(os.path.exists(out))
        codes = [gf.decode("FeCommand", bytes.fromhex(a[1].split("##")[1][1:]))["code"]
                 for a in self.args_of("cansend")]
        self.assertEqual(codes, ["StartCapture"] + ["RequestBlocks"] * 6)  # 2 runs x 3
        r = self.capture(self.capture_env([]), "-t", "0.3", "vcan0", "3", out, rc=1)
        self.assertIn("no block in 0.3 s", r.stderr)

    def test_capture_bad_arguments(self):
        env = self.capture_env([])
        out = os.path.join(self.tmp.name, "rec.csv")
        for args in ((), ("vcan0", "1"), ("-q", "vcan0", "1", out), ("vcan0", "1", out, "x")):
            r = self.capture(env, *args, rc=2)
            self.assertIn("Usage: capture.sh", r.stdout + r.stderr, args)
        for args in (("vcan0", "0", out), ("vcan0", "256", out), ("vcan0", "x", out),
                     ("-v", "nan", "vcan0", "1", out)):
            r = self.capture(env, *args, rc=2)
            self.assertIn("error:", r.stderr, args)

    def test_watch_state(self):
        r = self.script("watch-state.sh", "-n", "8", "vcan0")
        self.assertEqual(self.args_of("candump")[0], ["-L", "-n", "8", "vcan0,200:7FF"])
        states = [ln.split()[2] for ln in r.stdout.splitlines()]
        self.assertEqual(states, ["state=OPERATE", "state=IDLE", "state=CALIBRATE",
                                  "state=TRIM", "state=OPERATE", "state=FAULT"])

    def test_read_params_and_angle(self):
        r = self.script("read-params.sh", "-T", "500", "vcan1")
        self.assertEqual(self.args_of("candump")[0], ["-L", "-T", "500", "vcan1,210:7FF"])
        self.assertIn("IdentifiedParams valid=1 verified=1 h_N_per_m=12.5", r.stdout)
        self.assertIn("alpha_deg=10", r.stdout)
        r = self.script("read-angle.sh", "-a")
        self.assertIn("AngleOutput seq=255 valid=1", r.stdout)
        self.assertIn("phi_deg=-44.99999", r.stdout)

    def test_record_and_decode(self):
        out = os.path.join(self.tmp.name, "rec.log")
        self.script("record.sh", "-n", "3", out, "vcan0")
        self.assertEqual(self.args_of("candump")[0],
                         ["-L", "-n", "3", "vcan0,0:0,#FFFFFFFF"])
        with open(out) as f, open(self.log) as g:
            self.assertEqual(f.read(), g.read())
        r = self.script("decode.sh", out, "--no-frames")
        self.assertIn("summary: 33 lines, 33 frames", r.stdout)
        self.assertIn("seq Runner/Status", r.stdout)
        self.script("decode.sh", rc=2)


if __name__ == "__main__":
    if len(sys.argv) > 1 and not sys.argv[1].startswith("-"):
        CODEC_VECTORS = sys.argv.pop(1)
    CODEC_VECTORS = CODEC_VECTORS or os.environ.get("GYRO_CODEC_VECTORS")
    unittest.main(verbosity=2)
