#!/usr/bin/python3
"""Checks tools/gyro-hil.dbc against the frame layout of drivers/bus/include/gyro/bus/codec.hpp
(and docs/frontend.md §4 for the front-end mode's frames).

Loads the DBC with cantools if it is installed, else with canmatrix (Debian 12 has
python3-canmatrix but no cantools package), and checks: the eleven messages with their IDs,
CAN FD lengths, FD frame format (VFrameFormat) and senders; every signal inside its frame
and no two overlapping; the value tables; that byte strings built here by hand from the
codec.hpp layout decode to the expected physical values and that the DBC encodes those
values back to the same bytes.  With the path of the `codec_vectors` program (built from
tools/diag/codec_vectors.cpp) as argument or in $GYRO_CODEC_VECTORS, also that the C++
codec produces exactly these bytes and that they decode through the DBC.

Usage: test_dbc.py [CODEC_VECTORS_BINARY]    (exit 0 all passed, 1 a failure)
Without any DBC library it prints SKIPPED and exits 0.
"""

import math
import os
import struct
import subprocess
import sys
import unittest
from decimal import Decimal

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
DBC = os.environ.get("GYRO_DBC") or os.path.join(ROOT, "tools", "gyro-hil.dbc")
CODEC_VECTORS = None  # set from argv / environment in __main__


def crc16(data: bytes) -> int:  # CRC-16/CCITT-FALSE, written again on purpose
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def sealed(body: bytes) -> bytes:
    return body + struct.pack("<H", crc16(body))


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


# name: (id, length, sender)
MESSAGES = {
    "Command": (0x050, 20, "Diag"),
    "DriveVoltages": (0x110, 48, "Runner"),
    "CapacitanceSample": (0x120, 48, "Emulator"),
    "Status": (0x200, 32, "Runner"),
    "IdentifiedParams": (0x210, 24, "Runner"),
    "AngleOutput": (0x220, 32, "Runner"),
    # front-end mode (docs/frontend.md §4)
    "FeCommand": (0x060, 20, "Runner"),
    "FeTelemetry": (0x130, 48, "Emulator"),
    "DcVoltages": (0x140, 48, "Runner"),
    "AngleRate": (0x222, 16, "Runner"),
    "DeviceTruth": (0x230, 32, "Emulator"),
}
SAMPLE_MODE = ("Command", "DriveVoltages", "CapacitanceSample", "Status", "IdentifiedParams",
               "AngleOutput")
FRONT_END = ("FeCommand", "FeTelemetry", "DcVoltages", "AngleRate", "DeviceTruth")

ELECTRODES = ("x1", "x2", "x3", "x4", "y1", "y2", "y3", "y4")
V_COUNTS = (4200000, -4200000, 1, -1, 49999999, -50000000, 12345678, 0)
C_COUNTS = (1234567891, -1234567891, 1, 2000000000, -2000000000, 0, 1500000, -250000)
DC_COUNTS = (4200000, 4100000, 4300000, -4200000, 49999999, -50000000, 1, 0)
FE_FLOATS = (9.5e-8, -1.5e-9, 3.25e-8, 2.5e-9, 61512.5, 0.0125, -35000.0)
FE_FLOAT_NAMES = ("Cx_m", "Sx_m", "Cy_m", "Sy_m", "omega_rad_s", "u_E_V", "u_Q_V_per_m")

# The frames tools/diag/codec_vectors.cpp encodes, built by hand from the codec.hpp table.
HAND_BYTES = {
    "Command": sealed(struct.pack("<BBBx3fH", 0, 5, 1, 0.5, -1.25, 100.0, 0)),
    "DriveVoltages": sealed(struct.pack("<HHBxH8i6x", 0xBEEF, 0x1234, 3, 0, *V_COUNTS)),
    "CapacitanceSample": sealed(struct.pack("<HQH8iH", 65535, 0x0123456789ABCDEF,
                                            0x0002 | 0x8000, *C_COUNTS, 0)),
    "Status": sealed(struct.pack("<BBH6IH", 200, 3, 0xA55A, 4000000000, 123456789,
                                 3, 4, 5, 6, 0)),
    "IdentifiedParams": sealed(struct.pack("<BBH4fH", 9, 0x03, 0, 12.5, 125.0, 0.174533,
                                           10000.0, 0)),
    "AngleOutput": sealed(struct.pack("<BBHQ4fH", 255, 0x01, 0, 10000000, -0.785398,
                                      -0.7854, 1e-7, -2.5e-10, 0)),
    "FeCommand": sealed(struct.pack("<BBBx3fH", 0, 3, 1, 0.0, 2500.0, -1.5e6, 0)),
    "FeTelemetry": sealed(struct.pack("<HHQ7fBBBxH", 0xFFFE, 0x0010 | 0x0100 | 0x8000,
                                      123456789012, *FE_FLOATS, 2, 4, 7, 0)),
    "DcVoltages": sealed(struct.pack("<H6x8i6x", 0x0102, *DC_COUNTS)),
    "AngleRate": sealed(struct.pack("<BBH2fH", 77, 0x03, 0xFFFE, -3.5, 299.75, 3525)),  # age 352.5 us
    "DeviceTruth": sealed(struct.pack("<B3xQ4fH", 250, 10000000123, -3.0, -3.001, 300.0,
                                      1e-7, 0)),
}

# Physical values by DBC signal name (crc filled in below).
EXPECTED = {
    "Command": {"seq": 0, "code": 5, "arg_u8": 1, "arg0": 0.5, "arg1": -1.25,
                "arg2": 100.0},
    "DriveVoltages": dict({"seq": 0xBEEF, "answers_seq": 0x1234, "mode": 3},
                          **{"V_" + e: c * 1e-6 for e, c in zip(ELECTRODES, V_COUNTS)}),
    "CapacitanceSample": dict({"seq": 65535, "device_time_ns": 0x0123456789ABCDEF,
                               "overrange": 0, "stale": 1, "board_bits": 0,
                               "fault_injected": 1},
                              **{"C_" + e: c * 1e-6 for e, c in zip(ELECTRODES, C_COUNTS)}),
    "Status": {"seq": 200, "state": 3, "fault_code": 0xA55A, "periods": 4000000000,
               "frames_received": 123456789, "frames_lost": 3, "bad_frames": 4,
               "overruns": 5, "stale_samples": 6},
    "IdentifiedParams": {"seq": 9, "valid": 1, "verified": 1, "flags_other": 0,
                         "h_N_per_m": 12.5, "kn_N_per_m": 125.0,
                         "alpha_rad": f32(0.174533), "Q": 10000.0},
    "AngleOutput": {"seq": 255, "valid": 1, "flags_other": 0, "device_time_ns": 10000000,
                    "phi_rad": f32(-0.785398), "ideal_rad": f32(-0.7854), "a_m": f32(1e-7),
                    "b_m": f32(-2.5e-10)},
    "FeCommand": {"seq": 0, "code": 3, "arg_u8": 1, "arg0": 0.0, "arg1": 2500.0,
                  "arg2": -1.5e6},
    "FeTelemetry": dict({"seq": 0xFFFE, "overrange": 0, "status_bit1": 0, "deadline": 0,
                         "pull_in": 0, "pll_locked": 1, "energy_saturated": 0,
                         "quad_saturated": 0, "command_refused": 0, "record_ready": 1,
                         "board_bits": 0, "fault_injected": 1,
                         "device_time_ns": 123456789012, "mode": 2, "capture": 4,
                         "record_id": 7},
                        **{n: f32(v) for n, v in zip(FE_FLOAT_NAMES, FE_FLOATS)}),
    "DcVoltages": dict({"seq": 0x0102},
                       **{"V_" + e: c * 1e-6 for e, c in zip(ELECTRODES, DC_COUNTS)}),
    "AngleRate": {"seq": 77, "valid": 1, "retrim": 1, "flags_other": 0,
                  "answers_seq": 0xFFFE, "phi_rad": -3.5, "rate_rad_s": 299.75, "age_us": 352.5},
    "DeviceTruth": {"seq": 250, "device_time_ns": 10000000123, "theta_true_rad": -3.0,
                    "ideal_rad": f32(-3.001), "Omega_rad_s": 300.0, "a_m": f32(1e-7)},
}
for _n, _b in HAND_BYTES.items():
    EXPECTED[_n]["crc"] = struct.unpack_from("<H", _b, len(_b) - 2)[0]

CHOICES = {
    ("Status", "state"): {0: "IDLE", 1: "CALIBRATE", 2: "TRIM", 3: "OPERATE", 4: "FAULT"},
    ("DriveVoltages", "mode"): {0: "Safe", 1: "Excite", 2: "Free", 3: "Operate"},
    ("Command", "code"): {1: "StartCalibration", 2: "Operate", 3: "Rearm", 4: "Stop",
                          5: "SetRotationProfile", 6: "AddPerturbation", 7: "InjectFault"},
    ("FeCommand", "code"): {1: "SetMode", 2: "SetEnergyLoop", 3: "SetQuadLoop", 4: "SetPll",
                            5: "SetCaptureTiming", 6: "StartCapture", 7: "RequestBlocks"},
    ("FeTelemetry", "mode"): {0: "Safe", 1: "Hold", 2: "Run", 3: "Capture"},
    ("FeTelemetry", "capture"): {0: "Idle", 1: "Settle", 2: "Ramp", 3: "Hold", 4: "Record",
                                 5: "Transfer"},
}


class Sig:
    def __init__(self, name, start, size, little, signed, is_float, factor, offset, unit,
                 choices):
        self.name, self.start, self.size, self.little = name, start, size, little
        self.signed, self.is_float = signed, is_float
        self.factor, self.offset, self.unit = float(factor), float(offset), unit or ""
        self.choices = {int(k): str(v) for k, v in (choices or {}).items()}


class Msg:
    def __init__(self, name, frame_id, extended, length, is_fd, senders, signals):
        self.name, self.frame_id, self.extended = name, frame_id, extended
        self.length, self.is_fd, self.senders, self.signals = length, is_fd, senders, signals


class CantoolsDb:
    library = "cantools"

    def __init__(self, path):
        import cantools
        self.db = cantools.database.load_file(path, strict=True)

    def messages(self):
        out = []
        for m in self.db.messages:
            sigs = []
            for s in m.signals:
                scale = getattr(s, "scale", None)
                offset = getattr(s, "offset", None)
                if scale is None:
                    scale, offset = s.conversion.scale, s.conversion.offset
                sigs.append(Sig(s.name, s.start, s.length, s.byte_order == "little_endian",
                                s.is_signed, s.is_float, scale, offset, s.unit, s.choices))
            out.append(Msg(m.name, m.frame_id, m.is_extended_frame, m.length, m.is_fd,
                           list(m.senders), sigs))
        return out

    def decode(self, name, data):
        return self.db.get_message_by_name(name).decode(data, decode_choices=False,
                                                        scaling=True)

    def encode(self, name, values):
        return bytes(self.db.get_message_by_name(name).encode(values, scaling=True,
                                                              strict=False))


class CanmatrixDb:
    library = "canmatrix"

    def __init__(self, path):
        import logging
        logging.disable(logging.WARNING)  # "xls is not supported" and the like
        import canmatrix.formats
        self.db = canmatrix.formats.loadp_flat(path)

    def _frame(self, name):
        return self.db.frame_by_name(name)

    def messages(self):
        out = []
        for f in self.db.frames:
            sigs = [Sig(s.name, s.start_bit, s.size, s.is_little_endian, s.is_signed,
                        s.is_float, s.factor, s.offset, s.unit, s.values)
                    for s in f.signals]
            out.append(Msg(f.name, f.arbitration_id.id, f.arbitration_id.extended, f.size,
                           f.is_fd, list(f.transmitters), sigs))
        return out

    def decode(self, name, data):
        return {k: v.phys_value for k, v in self._frame(name).decode(bytearray(data)).items()}

    def encode(self, name, values):
        # canmatrix's encode takes raw values: scale here, rounding to the nearest count
        # as the C++ codec does (canmatrix's phys2raw truncates), in exact decimals.
        frame = self._frame(name)
        raw = {}
        for s in frame.signals:
            if s.name in values:
                v = values[s.name]
                raw[s.name] = float(v) if s.is_float else \
                    round((Decimal(repr(v)) - Decimal(s.offset)) / Decimal(s.factor))
        return bytes(frame.encode(raw))


def load_db():
    errors = []
    for cls in (CantoolsDb, CanmatrixDb):
        try:
            return cls(DBC)
        except ImportError as e:
            errors.append(f"{cls.library}: {e}")
    return None, errors


def close(a, b):
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


class TestDbc(unittest.TestCase):
    db = None

    def msgs(self):
        return {m.name: m for m in self.db.messages()}

    def test_crc_check_value(self):
        self.assertEqual(crc16(b"123456789"), 0x29B1)

    def test_messages_ids_lengths_fd_senders(self):
        msgs = self.msgs()
        self.assertEqual(set(msgs), set(MESSAGES))
        for name, (fid, length, sender) in MESSAGES.items():
            m = msgs[name]
            with self.subTest(name):
                self.assertEqual(m.frame_id, fid)
                self.assertFalse(m.extended)
                self.assertEqual(m.length, length)
                self.assertEqual(len(HAND_BYTES[name]), length)
                self.assertTrue(m.is_fd, "VFrameFormat must be StandardCAN_FD")
                self.assertEqual(m.senders, [sender])

    def test_signals_inside_frame_disjoint_seq_first_crc_last(self):
        for m in self.msgs().values():
            with self.subTest(m.name):
                used = set()
                for s in m.signals:
                    self.assertTrue(s.little, f"{s.name} must be little-endian")
                    bits = set(range(s.start, s.start + s.size))
                    self.assertLessEqual(max(bits), 8 * m.length - 1, s.name)
                    self.assertFalse(used & bits, f"{s.name} overlaps another signal")
                    used |= bits
                    if s.is_float:
                        self.assertEqual(s.size, 32, s.name)
                by = {s.name: s for s in m.signals}
                self.assertEqual(by["seq"].start, 0)
                self.assertEqual((by["crc"].start, by["crc"].size), (8 * m.length - 16, 16))
                self.assertEqual(set(by), set(EXPECTED[m.name]))

    def test_scalings_and_units(self):
        msgs = self.msgs()
        for e in ELECTRODES:
            c = next(s for s in msgs["CapacitanceSample"].signals if s.name == "C_" + e)
            self.assertEqual((c.size, c.signed, c.factor, c.offset, c.unit),
                             (32, True, 1e-6, 0.0, "fF"))
            for frame in ("DriveVoltages", "DcVoltages"):
                v = next(s for s in msgs[frame].signals if s.name == "V_" + e)
                self.assertEqual((v.size, v.signed, v.factor, v.offset, v.unit),
                                 (32, True, 1e-6, 0.0, "V"), frame)
        units = {("FeTelemetry", "Cx_m"): "m", ("FeTelemetry", "omega_rad_s"): "rad/s",
                 ("FeTelemetry", "u_E_V"): "V", ("FeTelemetry", "u_Q_V_per_m"): "V/m",
                 ("AngleRate", "phi_rad"): "rad", ("AngleRate", "rate_rad_s"): "rad/s",
                 ("DeviceTruth", "Omega_rad_s"): "rad/s", ("DeviceTruth", "a_m"): "m"}
        for (frame, sig), unit in units.items():
            s = next(s for s in msgs[frame].signals if s.name == sig)
            self.assertEqual((s.unit, s.is_float, s.size), (unit, True, 32), f"{frame}.{sig}")

    def test_value_tables(self):
        msgs = self.msgs()
        for (name, sig), table in CHOICES.items():
            s = next(s for s in msgs[name].signals if s.name == sig)
            self.assertEqual(s.choices, table, f"{name}.{sig}")

    def test_hand_built_bytes_decode_to_expected(self):
        for name, data in HAND_BYTES.items():
            got = self.db.decode(name, data)
            for k, want in EXPECTED[name].items():
                with self.subTest(frame=name, signal=k):
                    self.assertTrue(close(got[k], want), f"{got[k]} != {want}")

    def test_dbc_encodes_expected_values_to_hand_built_bytes(self):
        for name, data in HAND_BYTES.items():
            with self.subTest(name):
                self.assertEqual(self.db.encode(name, EXPECTED[name]).hex(), data.hex())

    def test_cpp_codec_produces_the_same_bytes(self):
        if not CODEC_VECTORS:
            self.skipTest("no codec_vectors binary given")
        out = subprocess.run([CODEC_VECTORS], check=True, capture_output=True,
                             text=True).stdout.splitlines()
        ids = {fid: n for n, (fid, _, _) in MESSAGES.items()}
        seen = []
        # codec_vectors: six sample-mode frames, seven Commands, five front-end frames,
        # seven FeCommands
        self.assertEqual(len(out), 6 + 7 + 5 + 7)
        for k, line in enumerate(out[18:], 1):
            ident, data = line.split()[2].split("##")
            self.assertEqual(int(ident, 16), MESSAGES["FeCommand"][0])
            got = self.db.decode("FeCommand", bytes.fromhex(data[1:]))
            self.assertEqual((got["seq"], got["code"]), (k, k))
        for line in out[:6] + out[13:18]:
            frame = line.split()[2]
            ident, data = frame.split("##")
            self.assertEqual(data[0], "1", "BRS flag")
            name = ids[int(ident, 16)]
            seen.append(name)
            self.assertEqual(data[1:], HAND_BYTES[name].hex().upper(), name)
            got = self.db.decode(name, bytes.fromhex(data[1:]))
            for k, want in EXPECTED[name].items():
                self.assertTrue(close(got[k], want), f"{name}.{k}: {got[k]} != {want}")
        self.assertEqual(seen, list(SAMPLE_MODE + FRONT_END))
        self.assertEqual(set(seen), set(MESSAGES))


if __name__ == "__main__":
    if len(sys.argv) > 1 and not sys.argv[1].startswith("-"):
        CODEC_VECTORS = sys.argv.pop(1)
    CODEC_VECTORS = CODEC_VECTORS or os.environ.get("GYRO_CODEC_VECTORS")
    db = load_db()
    if isinstance(db, tuple):
        print("SKIPPED: no DBC library (neither cantools nor canmatrix): "
              + "; ".join(db[1]) + " -- apt-get install python3-canmatrix")
        sys.exit(0)
    TestDbc.db = db
    print(f"test_dbc: {DBC} loaded with {db.library}")
    unittest.main(verbosity=2)
