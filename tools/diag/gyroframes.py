"""Hand-written codec of the gyro-hil CAN FD frames, for the diagnostic scripts.

Independent of the C++ codec (drivers/src/codec.cpp) and of the DBC
(tools/gyro-hil.dbc): written from the layout table in
drivers/include/gyro/bus/codec.hpp, so that the three can be checked against each other
(tests/test_dbc.py).  Standard library only (runs wherever python3 runs).

All frames are CAN FD, little-endian, start with a sequence counter and end with a
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over every
byte before it, stored little-endian in the last two bytes.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

RUN_STATES = {0: "IDLE", 1: "CALIBRATE", 2: "TRIM", 3: "OPERATE", 4: "FAULT"}
DRIVE_MODES = {0: "Safe", 1: "Excite", 2: "Free", 3: "Operate"}
COMMAND_CODES = {
    1: "StartCalibration",
    2: "Operate",
    3: "Rearm",
    4: "Stop",
    5: "SetRotationProfile",
    6: "AddPerturbation",
    7: "InjectFault",
}
ELECTRODES = ("x1", "x2", "x3", "x4", "y1", "y2", "y3", "y4")

# Frame lengths (bytes) by name, and which node sends each.
LENGTHS = {
    "Command": 20,
    "DriveVoltages": 48,
    "CapacitanceSample": 48,
    "Status": 32,
    "IdentifiedParams": 24,
    "AngleOutput": 32,
}
SENDERS = {
    "Command": "Diag",
    "DriveVoltages": "Runner",
    "CapacitanceSample": "Emulator",
    "Status": "Runner",
    "IdentifiedParams": "Runner",
    "AngleOutput": "Runner",
}
SEQ_BITS = {
    "Command": 8,
    "DriveVoltages": 16,
    "CapacitanceSample": 16,
    "Status": 8,
    "IdentifiedParams": 8,
    "AngleOutput": 8,
}


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE; crc16_ccitt(b"123456789") == 0x29B1."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def seal(payload: bytearray) -> bytearray:
    """Writes the CRC of payload[:-2] into payload[-2:] (little-endian)."""
    struct.pack_into("<H", payload, len(payload) - 2, crc16_ccitt(bytes(payload[:-2])))
    return payload


@dataclass
class BusConfig:
    """The part of BusConfig (drivers/include/gyro/bus/bus_config.hpp) a decoder needs."""

    command_id: int = 0x050
    drive_id: int = 0x110
    sample_id: int = 0x120
    status_id: int = 0x200
    params_id: int = 0x210
    angle_id: int = 0x220
    extended_ids: bool = False
    brs: bool = True
    capacitance_lsb_fF: float = 1e-6
    capacitance_offset_fF: float = 0.0
    voltage_lsb_V: float = 1e-6
    voltage_limit_V: float = 50.0
    sense_map: list = field(default_factory=lambda: list(range(8)))
    drive_map: list = field(default_factory=lambda: list(range(8)))

    def ids(self) -> dict:
        return {
            self.command_id: "Command",
            self.drive_id: "DriveVoltages",
            self.sample_id: "CapacitanceSample",
            self.status_id: "Status",
            self.params_id: "IdentifiedParams",
            self.angle_id: "AngleOutput",
        }

    def id_of(self, name: str) -> int:
        return {v: k for k, v in self.ids().items()}[name]

    @staticmethod
    def from_toml(path: str) -> "BusConfig":
        """Reads the [bus] table of a gyro-hil configuration (other keys ignored here)."""
        import tomllib

        with open(path, "rb") as f:
            bus = tomllib.load(f).get("bus", {})
        cfg = BusConfig()
        for key in (
            "command_id", "drive_id", "sample_id", "status_id", "params_id", "angle_id",
            "extended_ids", "brs", "capacitance_lsb_fF", "capacitance_offset_fF",
            "voltage_lsb_V", "voltage_limit_V", "sense_map", "drive_map",
        ):
            if key in bus:
                setattr(cfg, key, bus[key])
        for key in ("sense_map", "drive_map"):
            m = getattr(cfg, key)
            if sorted(m) != list(range(8)):
                raise ValueError(f"{path}: [bus] {key} is not a permutation of 0..7: {m}")
        return cfg


class DecodeError(Exception):
    """A frame of one of our IDs that does not decode; .kind is the CodecStatus name."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def _f32(data: bytes, off: int, name: str) -> float:
    v = struct.unpack_from("<f", data, off)[0]
    if not math.isfinite(v):
        raise DecodeError("NonFinite", f"{name} is not finite")
    return v


def decode(name: str, data: bytes, cfg: BusConfig | None = None) -> dict:
    """Decodes the payload of frame type `name` into {field: value}; raises DecodeError
    (WrongLength, BadCheck, NonFinite, OutOfRange) like the C++ codec."""
    cfg = cfg or BusConfig()
    want = LENGTHS[name]
    if len(data) != want:
        raise DecodeError("WrongLength", f"{name}: {len(data)} bytes, want {want}")
    crc = struct.unpack_from("<H", data, want - 2)[0]
    calc = crc16_ccitt(data[: want - 2])
    if crc != calc:
        raise DecodeError("BadCheck", f"{name}: crc 0x{crc:04X}, computed 0x{calc:04X}")
    u8 = lambda o: data[o]  # noqa: E731
    u16 = lambda o: struct.unpack_from("<H", data, o)[0]  # noqa: E731
    u32 = lambda o: struct.unpack_from("<I", data, o)[0]  # noqa: E731
    u64 = lambda o: struct.unpack_from("<Q", data, o)[0]  # noqa: E731
    i32 = lambda o: struct.unpack_from("<i", data, o)[0]  # noqa: E731
    out: dict = {}
    if name == "Command":
        code = u8(1)
        if code not in COMMAND_CODES:
            raise DecodeError("OutOfRange", f"Command: unknown code {code}")
        out = {"seq": u8(0), "code": COMMAND_CODES[code], "arg_u8": u8(2),
               "arg0": _f32(data, 4, "arg0"), "arg1": _f32(data, 8, "arg1"),
               "arg2": _f32(data, 12, "arg2")}
    elif name == "DriveVoltages":
        mode = u8(4)
        if mode not in DRIVE_MODES:
            raise DecodeError("OutOfRange", f"DriveVoltages: unknown mode {mode}")
        out = {"seq": u16(0), "answers_seq": u16(2), "mode": DRIVE_MODES[mode]}
        v = [0.0] * 8
        for k in range(8):
            volts = i32(8 + 4 * k) * cfg.voltage_lsb_V
            if abs(volts) > cfg.voltage_limit_V + 0.5 * cfg.voltage_lsb_V:
                raise DecodeError("OutOfRange",
                                  f"DriveVoltages: slot {k} {volts:.6f} V beyond the limit")
            v[cfg.drive_map[k]] = volts
        for e, volts in zip(ELECTRODES, v):
            out["V_" + e] = volts
    elif name == "CapacitanceSample":
        status = u16(10)
        out = {"seq": u16(0), "device_time_ns": u64(2), "status": status,
               "overrange": status & 1, "stale": (status >> 1) & 1,
               "fault_injected": (status >> 15) & 1}
        c = [0.0] * 8
        for k in range(8):
            c[cfg.sense_map[k]] = i32(12 + 4 * k) * cfg.capacitance_lsb_fF + \
                cfg.capacitance_offset_fF
        for e, fF in zip(ELECTRODES, c):
            out["C_" + e] = fF
    elif name == "Status":
        state = u8(1)
        if state not in RUN_STATES:
            raise DecodeError("OutOfRange", f"Status: unknown state {state}")
        out = {"seq": u8(0), "state": RUN_STATES[state], "fault_code": u16(2),
               "periods": u32(4), "frames_received": u32(8), "frames_lost": u32(12),
               "bad_frames": u32(16), "overruns": u32(20), "stale_samples": u32(24)}
    elif name == "IdentifiedParams":
        flags = u8(1)
        out = {"seq": u8(0), "valid": flags & 1, "verified": (flags >> 1) & 1,
               "h_N_per_m": _f32(data, 4, "h_N_per_m"),
               "kn_N_per_m": _f32(data, 8, "kn_N_per_m"),
               "alpha_rad": _f32(data, 12, "alpha_rad"), "Q": _f32(data, 16, "Q")}
        out["alpha_deg"] = math.degrees(out["alpha_rad"])
        if out["kn_N_per_m"] != 0:
            out["h_rel_pct"] = 100.0 * out["h_N_per_m"] / out["kn_N_per_m"]
    elif name == "AngleOutput":
        flags = u8(1)
        out = {"seq": u8(0), "valid": flags & 1, "device_time_ns": u64(4),
               "phi_rad": _f32(data, 12, "phi_rad"),
               "ideal_rad": _f32(data, 16, "ideal_rad"),
               "a_m": _f32(data, 20, "a_m"), "b_m": _f32(data, 24, "b_m")}
        out["phi_deg"] = math.degrees(out["phi_rad"])
        out["ideal_deg"] = math.degrees(out["ideal_rad"])
    else:
        raise KeyError(name)
    return out


def encode_command(code: int | str, seq: int = 0, arg_u8: int = 0,
                   args: tuple = (0.0, 0.0, 0.0)) -> bytes:
    """The 20-byte payload of a Command frame, sealed."""
    if isinstance(code, str):
        by_name = {v.lower(): k for k, v in COMMAND_CODES.items()}
        key = code.replace("-", "").replace("_", "").lower()
        if key not in by_name:
            raise ValueError(f"unknown command {code!r}; one of "
                             + ", ".join(COMMAND_CODES.values()))
        code = by_name[key]
    if code not in COMMAND_CODES:
        raise ValueError(f"command code {code} not in 1..7")
    if not 0 <= seq <= 255 or not 0 <= arg_u8 <= 255:
        raise ValueError("seq and arg_u8 must be 0..255")
    a = [float(x) for x in args] + [0.0] * (3 - len(args))
    for x in a:
        try:
            f = struct.unpack("<f", struct.pack("<f", x))[0]
        except OverflowError:
            f = math.inf
        if not math.isfinite(x) or not math.isfinite(f):
            raise ValueError(f"argument {x} is not a finite float32")
    p = bytearray(20)
    struct.pack_into("<BBBx3f", p, 0, seq, code, arg_u8, *a[:3])
    return bytes(seal(p))


def cansend_text(can_id: int, data: bytes, extended: bool = False, brs: bool = True) -> str:
    """The frame as cansend takes it (and candump -L prints it): e.g. 050##1<HEX>."""
    ident = f"{can_id:08X}" if extended else f"{can_id:03X}"
    return f"{ident}##{1 if brs else 0}{data.hex().upper()}"
