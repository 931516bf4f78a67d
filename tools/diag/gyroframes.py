"""Hand-written codec of the gyro-hil CAN FD frames, for the diagnostic scripts.

Independent of the C++ codec (drivers/bus/src/codec.cpp) and of the DBC
(tools/gyro-hil.dbc): written from the layout table in
drivers/bus/include/gyro/bus/codec.hpp and, for the front-end mode's frames, from
docs/frontend.md §3-§4, so that the three can be checked against each other
(tests/diag/test_dbc.py, tests/diag/test_diag_tools.py).  Standard library only (runs
wherever python3 runs).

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
# front-end mode (docs/frontend.md §4)
FE_COMMAND_CODES = {
    1: "SetMode",
    2: "SetEnergyLoop",
    3: "SetQuadLoop",
    4: "SetPll",
    5: "SetCaptureTiming",
    6: "StartCapture",
    7: "RequestBlocks",
}
FE_MODES = {0: "Safe", 1: "Hold", 2: "Run", 3: "Capture"}
CAPTURE_PHASES = {0: "Idle", 1: "Settle", 2: "Ramp", 3: "Hold", 4: "Record", 5: "Transfer"}
# FeTelemetry status bits by name
FE_STATUS_BITS = {"overrange": 0x0001, "deadline": 0x0004, "pull_in": 0x0008,
                  "pll_locked": 0x0010, "energy_saturated": 0x0020,
                  "quad_saturated": 0x0040, "command_refused": 0x0080,
                  "record_ready": 0x0100, "fault_injected": 0x8000}

SAMPLE_MODE_FRAMES = ("Command", "DriveVoltages", "CapacitanceSample", "Status",
                      "IdentifiedParams", "AngleOutput")
FRONT_END_FRAMES = ("FeCommand", "FeTelemetry", "DcVoltages", "AngleRate", "DeviceTruth")

# Frame lengths (bytes) by name, and which node sends each.
LENGTHS = {
    "Command": 20,
    "DriveVoltages": 48,
    "CapacitanceSample": 48,
    "Status": 32,
    "IdentifiedParams": 24,
    "AngleOutput": 32,
    "FeCommand": 20,
    "FeTelemetry": 48,
    "DcVoltages": 48,
    "AngleRate": 16,
    "DeviceTruth": 32,
}
SENDERS = {
    "Command": "Diag",
    "DriveVoltages": "Runner",
    "CapacitanceSample": "Emulator",
    "Status": "Runner",
    "IdentifiedParams": "Runner",
    "AngleOutput": "Runner",
    "FeCommand": "Runner",
    "FeTelemetry": "Emulator",
    "DcVoltages": "Runner",
    "AngleRate": "Runner",
    "DeviceTruth": "Emulator",
}
SEQ_BITS = {
    "Command": 8,
    "DriveVoltages": 16,
    "CapacitanceSample": 16,
    "Status": 8,
    "IdentifiedParams": 8,
    "AngleOutput": 8,
    "FeCommand": 8,
    "FeTelemetry": 16,
    "DcVoltages": 16,
    "AngleRate": 8,
    "DeviceTruth": 8,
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
    fe_command_id: int = 0x060
    telemetry_id: int = 0x130
    dc_id: int = 0x140
    angle_rate_id: int = 0x222
    truth_id: int = 0x230
    isotp_data_id: int = 0x700
    isotp_fc_id: int = 0x701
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
            self.fe_command_id: "FeCommand",
            self.telemetry_id: "FeTelemetry",
            self.dc_id: "DcVoltages",
            self.angle_rate_id: "AngleRate",
            self.truth_id: "DeviceTruth",
        }

    def isotp_ids(self) -> dict:
        """The record transfer's ISO-TP IDs (docs/frontend.md §6): not codec frames."""
        return {self.isotp_data_id: "IsoTpData", self.isotp_fc_id: "IsoTpFlowControl"}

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
            "fe_command_id", "telemetry_id", "dc_id", "angle_rate_id", "truth_id",
            "isotp_data_id", "isotp_fc_id",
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


def averaged_variables(cx: float, sx: float, cy: float, sy: float) -> dict:
    """E, Q, R, S, L and theta of docs/frontend.md §3 from the demodulated x and y."""
    r = cx * cx + sx * sx - cy * cy - sy * sy
    s = 2 * (cx * cy + sx * sy)
    return {"E": cx * cx + sx * sx + cy * cy + sy * sy, "Q": 2 * (cx * sy - cy * sx),
            "R": r, "S": s, "L": 2 * (cx * sx + cy * sy), "theta_rad": 0.5 * math.atan2(s, r)}


def _voltages(name: str, data: bytes, cfg: BusConfig) -> dict:
    """The eight i32 voltages at byte 8 (DriveVoltages, DcVoltages), by electrode."""
    v = [0.0] * 8
    for k in range(8):
        volts = struct.unpack_from("<i", data, 8 + 4 * k)[0] * cfg.voltage_lsb_V
        if abs(volts) > cfg.voltage_limit_V + 0.5 * cfg.voltage_lsb_V:
            raise DecodeError("OutOfRange", f"{name}: slot {k} {volts:.6f} V beyond the limit")
        v[cfg.drive_map[k]] = volts
    return {"V_" + e: volts for e, volts in zip(ELECTRODES, v)}


def _decode_frontend(name: str, data: bytes, cfg: BusConfig) -> dict:
    u8 = lambda o: data[o]  # noqa: E731
    u16 = lambda o: struct.unpack_from("<H", data, o)[0]  # noqa: E731
    u64 = lambda o: struct.unpack_from("<Q", data, o)[0]  # noqa: E731
    if name == "FeCommand":
        code = u8(1)
        if code not in FE_COMMAND_CODES:
            raise DecodeError("OutOfRange", f"FeCommand: unknown code {code}")
        return {"seq": u8(0), "code": FE_COMMAND_CODES[code], "arg_u8": u8(2),
                "arg0": _f32(data, 4, "arg0"), "arg1": _f32(data, 8, "arg1"),
                "arg2": _f32(data, 12, "arg2")}
    if name == "FeTelemetry":
        names = ("Cx_m", "Sx_m", "Cy_m", "Sy_m", "omega_rad_s", "u_E_V", "u_Q_V_per_m")
        f = {n: _f32(data, 12 + 4 * k, n) for k, n in enumerate(names)}
        mode, phase = u8(40), u8(41)
        if mode not in FE_MODES or phase not in CAPTURE_PHASES:
            raise DecodeError("OutOfRange", f"FeTelemetry: mode {mode} / capture {phase}")
        status = u16(2)
        out = {"seq": u16(0), "status": status, "device_time_ns": u64(4), **f,
               "mode": FE_MODES[mode], "capture": CAPTURE_PHASES[phase],
               "record_id": u8(42)}
        out.update({k: int(bool(status & bit)) for k, bit in FE_STATUS_BITS.items()})
        av = averaged_variables(f["Cx_m"], f["Sx_m"], f["Cy_m"], f["Sy_m"])
        out.update(av)
        out["theta_deg"] = math.degrees(av["theta_rad"])
        return out
    if name == "DcVoltages":
        return {"seq": u16(0), **_voltages(name, data, cfg)}
    if name == "AngleRate":
        flags = u8(1)
        out = {"seq": u8(0), "valid": flags & 1, "retrim": (flags >> 1) & 1,
               "answers_seq": u16(2), "phi_rad": _f32(data, 4, "phi_rad"),
               "rate_rad_s": _f32(data, 8, "rate_rad_s"), "age_us": 0.1 * u16(12)}
        out["phi_deg"] = math.degrees(out["phi_rad"])
        return out
    if name == "DeviceTruth":
        out = {"seq": u8(0), "device_time_ns": u64(4),
               "theta_true_rad": _f32(data, 12, "theta_true_rad"),
               "ideal_rad": _f32(data, 16, "ideal_rad"),
               "Omega_rad_s": _f32(data, 20, "Omega_rad_s"), "a_m": _f32(data, 24, "a_m")}
        out["theta_true_deg"] = math.degrees(out["theta_true_rad"])
        out["ideal_deg"] = math.degrees(out["ideal_rad"])
        return out
    raise KeyError(name)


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
        out.update(_voltages(name, data, cfg))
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
        out = _decode_frontend(name, data, cfg)
    return out


def command_code(name: str, codes: dict = COMMAND_CODES) -> int | None:
    """The code of a command name (case, - and _ do not matter), or None."""
    by_name = {v.lower(): k for k, v in codes.items()}
    return by_name.get(name.replace("-", "").replace("_", "").lower())


def encode_command(code: int | str, seq: int = 0, arg_u8: int = 0,
                   args: tuple = (0.0, 0.0, 0.0), codes: dict = COMMAND_CODES) -> bytes:
    """The 20-byte payload of a Command frame (codes=FE_COMMAND_CODES: an FeCommand frame,
    the same layout), sealed."""
    if isinstance(code, str):
        named = command_code(code, codes)
        if named is None:
            raise ValueError(f"unknown command {code!r}; one of "
                             + ", ".join(codes.values()))
        code = named
    if code not in codes:
        raise ValueError(f"command code {code} not in 1..{max(codes)}")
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


def encode_fe_command(code: int | str, seq: int = 0, arg_u8: int = 0,
                      args: tuple = (0.0, 0.0, 0.0)) -> bytes:
    """The 20-byte payload of an FeCommand frame (docs/frontend.md §4), sealed."""
    return encode_command(code, seq, arg_u8, args, FE_COMMAND_CODES)


def isotp_pci(data: bytes) -> dict:
    """The protocol control information of one ISO 15765-2 frame (CAN FD framing):
    {"type": "SF"|"FF"|"CF"|"FC", ...}; raises DecodeError("WrongLength") when the frame
    is too short for its PCI and ("OutOfRange") for an unknown type."""
    if not data:
        raise DecodeError("WrongLength", "ISO-TP: empty frame")
    kind, low = data[0] >> 4, data[0] & 0x0F
    need = {0: 1 if low else 2, 1: 2, 2: 1, 3: 3}.get(kind)
    if need is None:
        raise DecodeError("OutOfRange", f"ISO-TP: unknown frame type {kind}")
    if len(data) < need:
        raise DecodeError("WrongLength", f"ISO-TP: {len(data)} bytes")
    if kind == 0:  # single frame; length 0 in the nibble: the CAN FD escape
        n, off = (low, 1) if low else (data[1], 2)
        return {"type": "SF", "length": n, "payload": bytes(data[off:off + n])}
    if kind == 1:  # first frame; 12-bit length, 0: a 32-bit length follows
        n, off = (low << 8) | data[1], 2
        if n == 0:
            if len(data) < 6:
                raise DecodeError("WrongLength", "ISO-TP: short escaped first frame")
            n, off = struct.unpack_from(">I", data, 2)[0], 6
        return {"type": "FF", "length": n, "payload": bytes(data[off:])}
    if kind == 2:
        return {"type": "CF", "sn": low, "payload": bytes(data[1:])}
    return {"type": "FC", "fs": low, "bs": data[1], "st_min": data[2]}


def cansend_text(can_id: int, data: bytes, extended: bool = False, brs: bool = True) -> str:
    """The frame as cansend takes it (and candump -L prints it): e.g. 050##1<HEX>."""
    ident = f"{can_id:08X}" if extended else f"{can_id:03X}"
    return f"{ident}##{1 if brs else 0}{data.hex().upper()}"


def protect_negative_numbers(argv: list) -> list:
    """argparse takes "-1.5e6" for an option (its number pattern has no exponent): a
    leading space keeps such a number an argument, and float() ignores it."""
    out = []
    for t in argv:
        try:
            float(t)
            is_number = t.startswith("-")
        except ValueError:
            is_number = False
        out.append(" " + t if is_number else t)
    return out
