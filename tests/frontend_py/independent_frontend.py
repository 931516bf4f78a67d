#!/usr/bin/python3
"""An independent front-end board for gyro-rt's front-end mode, over the UDP bus.

Written from docs/frontend.md, docs/design.md section 4, README.md, tools/gyro-hil.dbc
and config/gyro-hil.toml alone, without reading the project's sources, so that it tests
the interface document as much as the runner.

The device: a 2-DOF linear resonator (mass m, stiffness k_n I plus the mismatch h at
alpha, isotropic damping from Q, rotation rate Omega with Coriolis and centrifugal terms
in the device frame), plus the electrostatic stiffness, force and force per volt of the
doc's capacitance model, linearised about rest. It is propagated exactly (matrix
exponential of the augmented linear system: position, velocity, the reference's cos/sin
generator and the static electrode force) over loop sub-steps of the inner rate, with
the loops' efforts held over each sub-step. The loops, the PLL and the telemetry use the
demodulated variables against the board's own reference psi (the osculating elements
seen from inertial space, what a low-pass over whole carrier periods gives). The capture
runs one inner sample at a time (the deflection's voltages, stiffness and force at each
sample); its record is the exact ring-down of the linear system at the DC voltages,
sampled at the inner rate (transition matrix per inner sample), plus read-out noise.

Not real-time: a test peer. Pure Python 3 with numpy and scipy (Debian packages).
"""

import argparse
import json
import math
import select
import socket
import struct
import sys
import time

import numpy as np
from scipy.linalg import expm

# ---------------------------------------------------------------- checks (CRCs)


def _crc16_table():
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


def _crc32_table():
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_CRC16 = _crc16_table()
_CRC32 = _crc32_table()


def crc16_ccitt_false(data):
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC16[((crc >> 8) ^ b) & 0xFF]
    return crc


def crc32_ieee(data):
    """CRC-32 (IEEE 802.3, reflected, init and final xor 0xFFFFFFFF), as zlib's crc32."""
    crc = 0xFFFFFFFF
    for b in data:
        crc = (crc >> 8) ^ _CRC32[(crc ^ b) & 0xFF]
    return crc ^ 0xFFFFFFFF


def seal(body):
    """Appends the little-endian CRC-16 over every byte before it."""
    return body + struct.pack("<H", crc16_ccitt_false(body))


def check_ok(frame):
    return len(frame) >= 2 and struct.unpack_from("<H", frame, len(frame) - 2)[0] == \
        crc16_ccitt_false(frame[:-2])


# ---------------------------------------------------------------- frame IDs and codecs

DEFAULT_IDS = {
    "command": 0x050, "status": 0x200, "params": 0x210, "angle": 0x220,
    "fe_command": 0x060, "fe_telemetry": 0x130, "dc_voltages": 0x140,
    "angle_rate": 0x222, "device_truth": 0x230, "isotp_data": 0x700, "isotp_fc": 0x701,
}

# Command (0x050) codes, docs/design.md section 4.
CMD_START_CALIBRATION, CMD_OPERATE, CMD_REARM, CMD_STOP = 1, 2, 3, 4
# FeCommand codes, docs/frontend.md section 4.
FE_SET_MODE, FE_SET_ENERGY, FE_SET_QUAD, FE_SET_PLL = 1, 2, 3, 4
FE_SET_CAPTURE_TIMING, FE_START_CAPTURE, FE_REQUEST_BLOCKS = 5, 6, 7
MODE_SAFE, MODE_HOLD, MODE_RUN, MODE_CAPTURE = 0, 1, 2, 3
PH_IDLE, PH_SETTLE, PH_RAMP, PH_HOLD, PH_RECORD, PH_TRANSFER = 0, 1, 2, 3, 4, 5
ST_CLIPPED, ST_DEADLINE, ST_STOP_HIT, ST_PLL_LOCKED = 0x0001, 0x0004, 0x0008, 0x0010
ST_E_SAT, ST_Q_SAT, ST_REFUSED, ST_RECORD_READY = 0x0020, 0x0040, 0x0080, 0x0100


def f32_fits(x):
    """True when x is finite and stays finite as a float32."""
    return math.isfinite(x) and abs(x) < 3.4e38


def encode_command(seq, code, arg_u8=0, args=(0.0, 0.0, 0.0)):
    """Command (0x050) and FeCommand (0x060) share this 20-byte layout."""
    return seal(struct.pack("<BBBB3fH", seq & 0xFF, code, arg_u8, 0, *args, 0))


def decode_command(frame):
    seq, code, arg_u8, _r, a0, a1, a2, _r2 = struct.unpack_from("<BBBB3fH", frame)
    return {"seq": seq, "code": code, "arg_u8": arg_u8, "args": (a0, a1, a2)}


def encode_telemetry(seq, status, t_ns, elements, omega, u_e, u_q, mode, phase, rec_id):
    body = struct.pack("<HHQ4ffffBBBBH", seq & 0xFFFF, status & 0xFFFF, t_ns, *elements,
                       omega, u_e, u_q, mode, phase, rec_id, 0, 0)
    return seal(body)


def decode_telemetry(frame):
    v = struct.unpack_from("<HHQ4ffffBBB", frame)
    return {"seq": v[0], "status": v[1], "t_ns": v[2], "elements": v[3:7], "omega": v[7],
            "u_E": v[8], "u_Q": v[9], "mode": v[10], "phase": v[11], "record_id": v[12]}


def encode_dc_voltages(seq, volts_wire, lsb_V):
    counts = [int(round(v / lsb_V)) for v in volts_wire]
    return seal(struct.pack("<HHI8i6x", seq & 0xFFFF, 0, 0, *counts))


def decode_dc_voltages(frame, lsb_V):
    v = struct.unpack_from("<HHI8i", frame)
    return {"seq": v[0], "volts_wire": [c * lsb_V for c in v[3:11]]}


def encode_angle_rate(seq, flags, answers_seq, phi, rate):
    return seal(struct.pack("<BBHffH", seq & 0xFF, flags, answers_seq & 0xFFFF, phi, rate, 0))


def decode_angle_rate(frame):
    seq, flags, answers, phi, rate, age = struct.unpack_from("<BBHffH", frame)
    # age: phi's instant before the answered telemetry's device time, in 0.1 us
    return {"seq": seq, "flags": flags, "answers_seq": answers, "phi": phi, "rate": rate,
            "age_s": age * 1e-7}


def encode_device_truth(seq, t_ns, theta, ideal, omega, a_m):
    return seal(struct.pack("<BBHQffffH", seq & 0xFF, 0, 0, t_ns, theta, ideal, omega, a_m, 0))


def decode_status(frame):
    v = struct.unpack_from("<BBH6I", frame)
    return {"seq": v[0], "state": v[1], "fault_code": v[2], "periods": v[3],
            "frames_received": v[4], "frames_lost": v[5], "bad_frames": v[6],
            "overruns": v[7], "stale_samples": v[8]}


def decode_params(frame):
    seq, flags, _r, h, kn, alpha, q = struct.unpack_from("<BBHffff", frame)
    return {"seq": seq, "flags": flags, "h_N_per_m": h, "kn_N_per_m": kn,
            "alpha_rad": alpha, "Q": q}


def decode_angle_output(frame):
    seq, flags, _r, t_ns, phi, ideal, a, b = struct.unpack_from("<BBHQffff", frame)
    return {"seq": seq, "flags": flags, "t_ns": t_ns, "phi": phi, "ideal": ideal,
            "a_m": a, "b_m": b}


EXPECTED_LEN = {"command": 20, "fe_command": 20, "dc_voltages": 48, "angle_rate": 16,
                "status": 32, "params": 24, "angle": 32, "fe_telemetry": 48}

# ---------------------------------------------------------------- UDP bus (cannelloni v2)

CAN_EFF_FLAG = 0x80000000
CANFD_LEN_FLAG = 0x80
CANFD_BRS = 0x01


def pack_datagram(seq_no, frames, brs=True):
    """One cannelloni v2 DATA datagram: version 2, op 0, seq_no u8, count u16 BE, then
    per frame can_id u32 BE, len u8 (| 0x80 for FD), the FD flags byte, the data."""
    out = bytearray(struct.pack(">BBBH", 2, 0, seq_no & 0xFF, len(frames)))
    for can_id, data in frames:
        out += struct.pack(">IBB", can_id, len(data) | CANFD_LEN_FLAG,
                           CANFD_BRS if brs else 0)
        out += data
    return bytes(out)


def unpack_datagram(datagram):
    """Returns (seq_no, [(can_id, data, is_fd)]); raises ValueError on a bad datagram."""
    if len(datagram) < 5:
        raise ValueError("short datagram")
    version, op, seq_no, count = struct.unpack_from(">BBBH", datagram)
    if version != 2 or op != 0:
        raise ValueError("not a cannelloni v2 DATA datagram")
    frames, pos = [], 5
    for _ in range(count):
        if pos + 5 > len(datagram):
            raise ValueError("truncated frame header")
        can_id, length = struct.unpack_from(">IB", datagram, pos)
        pos += 5
        is_fd = bool(length & CANFD_LEN_FLAG)
        if is_fd:
            pos += 1  # the FD flags byte
        n = length & 0x7F
        if pos + n > len(datagram):
            raise ValueError("truncated frame data")
        frames.append((can_id, bytes(datagram[pos:pos + n]), is_fd))
        pos += n
    return seq_no, frames


class UdpBus:
    """Binds its own port; sends every frame, one a datagram, to each peer port."""

    def __init__(self, host, own_port, peer_ports, brs=True):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.sock.bind((host, own_port))
        self.sock.setblocking(False)
        self.peers = [(host, p) for p in peer_ports]
        self.seq_no = 0
        self.brs = brs
        self.bad_datagrams = 0

    def send(self, can_id, data):
        datagram = pack_datagram(self.seq_no, [(can_id, data)], self.brs)
        self.seq_no = (self.seq_no + 1) & 0xFF
        for peer in self.peers:
            try:
                self.sock.sendto(datagram, peer)
            except OSError:
                pass  # a peer not bound yet: as on CAN, nobody listening is not an error

    def receive(self, timeout_s):
        """Frames that arrive within timeout_s (all of those already queued)."""
        out = []
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        while ready:
            try:
                datagram, _addr = self.sock.recvfrom(4096)
            except BlockingIOError:
                break
            try:
                out.extend(unpack_datagram(datagram)[1])
            except ValueError:
                self.bad_datagrams += 1
        return out


# ---------------------------------------------------------------- ISO-TP (ISO 15765-2, CAN FD)

ISOTP_PAD = 0xCC
FD_FRAME_LEN = 64


def stmin_seconds(byte):
    """STmin of a flow-control frame: 0x00-0x7F ms, 0xF1-0xF9 100-900 us, else 127 ms."""
    if byte <= 0x7F:
        return byte * 1e-3
    if 0xF1 <= byte <= 0xF9:
        return (byte - 0xF0) * 1e-4
    return 0.127


def _pad(frame):
    return bytes(frame) + bytes([ISOTP_PAD]) * (FD_FRAME_LEN - len(frame))


def isotp_segments(message):
    """The frames of one message: a single frame, or a first frame (then consecutive
    frames). Every frame is padded to 64 bytes with 0xCC (docs/frontend.md section 6)."""
    n = len(message)
    if n <= 7:
        return [_pad(bytes([n]) + message)]
    if n <= 62:
        return [_pad(bytes([0x00, n]) + message)]
    if n <= 4095:
        first = bytes([0x10 | (n >> 8), n & 0xFF]) + message[:62]
        pos = 62
    else:
        first = bytes([0x10, 0x00]) + struct.pack(">I", n) + message[:58]
        pos = 58
    frames, sn = [_pad(first)], 1
    while pos < n:
        frames.append(_pad(bytes([0x20 | sn]) + message[pos:pos + 63]))
        pos += 63
        sn = (sn + 1) & 0x0F
    return frames


class IsoTpReceiver:
    """A minimal ISO-TP receiver (for the offline tests): feed() frames, get messages."""

    def __init__(self):
        self.buf, self.expected, self.next_sn = None, 0, 1

    def feed(self, frame):
        """Returns ('message', bytes), ('flow_control', None) after a first frame,
        ('error', text) or (None, None)."""
        pci = frame[0] >> 4
        if pci == 0:
            n = frame[0] & 0x0F
            if n == 0:
                return "message", bytes(frame[2:2 + frame[1]])
            return "message", bytes(frame[1:1 + n])
        if pci == 1:
            n = ((frame[0] & 0x0F) << 8) | frame[1]
            start = 2
            if n == 0:
                n, start = struct.unpack_from(">I", frame, 2)[0], 6
            self.buf, self.expected, self.next_sn = bytearray(frame[start:]), n, 1
            return "flow_control", None
        if pci == 2 and self.buf is not None:
            if frame[0] & 0x0F != self.next_sn:
                self.buf = None
                return "error", "sequence number"
            self.buf += frame[1:]
            self.next_sn = (self.next_sn + 1) & 0x0F
            if len(self.buf) >= self.expected:
                msg, self.buf = bytes(self.buf[:self.expected]), None
                return "message", msg
        return None, None


class IsoTpSender:
    """Sends queued messages as ISO-TP over the bus, pacing consecutive frames at the
    receiver's STmin in *device* time (lockstep: the front end's clock is device time),
    honouring the block size and FS = wait / overflow. poll(now_s) is called each tick."""

    FC_TIMEOUT_S = 1.0  # N_Bs, wall seconds

    def __init__(self, send):
        self.send = send
        self.queue = []          # messages (bytes) waiting
        self.frames = None       # frames of the message in flight
        self.index = 0
        self.waiting_fc_since = None
        self.block_size, self.stmin_s, self.in_block = 0, 0.0, 0
        self.next_due_s = None   # device time the next consecutive frame may go
        self.aborted = 0

    def busy(self):
        return bool(self.queue) or self.frames is not None

    def start(self, now_s):
        """Sends the next message's first (or single) frame."""
        t_virtual = now_s if self.next_due_s is None else max(self.next_due_s, now_s)
        self.frames = isotp_segments(self.queue.pop(0))
        self.send(self.frames[0])
        self.index = 1
        self.next_due_s = t_virtual + self.stmin_s
        if len(self.frames) == 1:
            self.frames = None
        else:
            self.waiting_fc_since = time.monotonic()

    def on_flow_control(self, frame):
        if self.frames is None or self.waiting_fc_since is None or frame[0] >> 4 != 3:
            return
        status = frame[0] & 0x0F
        if status == 1:  # wait: keep waiting, restart the timer
            self.waiting_fc_since = time.monotonic()
            return
        if status != 0:  # overflow or reserved: abandon this message
            self.frames, self.waiting_fc_since = None, None
            self.aborted += 1
            return
        self.block_size, self.stmin_s = frame[1], stmin_seconds(frame[2])
        self.in_block, self.waiting_fc_since = 0, None
        self.next_due_s = None  # the first consecutive frame goes at the next poll

    def poll(self, now_s):
        """Sends what is due by device time now_s."""
        while True:
            if self.frames is None:
                if not self.queue or (self.next_due_s is not None
                                      and now_s + 1e-12 < self.next_due_s):
                    return
                self.start(now_s)
                continue
            if self.waiting_fc_since is not None:
                if time.monotonic() - self.waiting_fc_since > self.FC_TIMEOUT_S:
                    self.frames, self.waiting_fc_since = None, None
                    self.aborted += 1
                    continue
                return
            if self.next_due_s is None:
                self.next_due_s = now_s
            if now_s + 1e-12 < self.next_due_s:
                return
            # Frame k goes at (virtual) device time t_fc + k STmin: a poll once a tick
            # sends those due since the last one, keeping the average rate 1/STmin.
            self.send(self.frames[self.index])
            self.index += 1
            self.in_block += 1
            self.next_due_s += self.stmin_s
            if self.index >= len(self.frames):
                self.frames = None
            elif self.block_size and self.in_block >= self.block_size:
                self.waiting_fc_since = time.monotonic()


# ---------------------------------------------------------------- record blocks

RECORD_MAGIC = 0x43525947  # "GYRC"
BLOCK_TAG = 0x52  # 'R'


def record_blocks(record_id, xy_m, rate_Hz, release_ns, zero_xy, block_bytes):
    """The doc section 6 blocks of a record: block 0 the 32-byte header, then the samples
    x0, y0, x1, y1 ... as f32, block_bytes a block; each block with its CRC-32."""
    samples = np.asarray(xy_m, dtype="<f4").reshape(-1)
    header = struct.pack("<IIdQff", RECORD_MAGIC, len(samples) // 2, rate_Hz, release_ns,
                         zero_xy[0], zero_xy[1])
    data = samples.tobytes()
    payloads = [header] + [data[i:i + block_bytes] for i in range(0, len(data), block_bytes)]
    count = len(payloads)
    blocks = []
    for index, payload in enumerate(payloads):
        body = struct.pack("<BBHHH", BLOCK_TAG, record_id, index, count, len(payload)) + payload
        blocks.append(body + struct.pack("<I", crc32_ieee(body)))
    return blocks


def parse_block(block):
    """Checks one block; returns (record_id, index, count, payload) or raises ValueError."""
    if len(block) < 12 or block[0] != BLOCK_TAG:
        raise ValueError("not a record block")
    _tag, rec, index, count, n = struct.unpack_from("<BBHHH", block)
    if len(block) != 12 + n:
        raise ValueError("length")
    if struct.unpack_from("<I", block, 8 + n)[0] != crc32_ieee(block[:8 + n]):
        raise ValueError("CRC-32")
    return rec, index, count, bytes(block[8:8 + n])


# ---------------------------------------------------------------- electrodes (doc section 2)


class Electrodes:
    """The doc's capacitance model, electrode order x1..x4, y1..y4.

    Electrode k of axis i (other axis j): C = eps0 t (g + so N j)/(d + sg i), with
    sg = (-1, -1, +1, +1) (i1, i2 close as i grows) and so = (-1, +1, -1, +1) (i2, i4
    widen as j grows). The force is +grad of W = 1/2 sum C V^2 at constant voltage, so
    the electrostatic stiffness is -Hess W. Real-time safety: not a concern (test peer).
    """

    SIGMA_GAP = (-1, -1, 1, 1)
    SIGMA_OVERLAP = (-1, 1, -1, 1)
    FEEDBACK_SIGN = (1, 1, -1, -1)

    def __init__(self, g_m, d_m, t_m, N, eps0_F_per_m):
        self.g, self.d, self.t, self.N, self.eps0 = g_m, d_m, t_m, N, eps0_F_per_m
        et = eps0_F_per_m * t_m
        self.grad, self.hess = [], []
        for k in range(8):
            sg, so = self.SIGMA_GAP[k % 4], self.SIGMA_OVERLAP[k % 4]
            d_own = -sg * et * g_m / d_m ** 2       # dC/di at rest
            d_other = so * N * et / d_m             # dC/dj at rest
            h_own = 2.0 * et * g_m / d_m ** 3       # d2C/di2
            h_cross = -sg * so * N * et / d_m ** 2  # d2C/didj
            if k < 4:
                self.grad.append(np.array([d_own, d_other]))
                self.hess.append(np.array([[h_own, h_cross], [h_cross, 0.0]]))
            else:
                self.grad.append(np.array([d_other, d_own]))
                self.hess.append(np.array([[0.0, h_cross], [h_cross, h_own]]))

    def capacitance(self, k, q):
        """C of electrode k at deflection q = (x, y) (for the read-out check)."""
        own, other = (q[0], q[1]) if k < 4 else (q[1], q[0])
        sg, so = self.SIGMA_GAP[k % 4], self.SIGMA_OVERLAP[k % 4]
        return self.eps0 * self.t * (self.g + so * self.N * other) / (self.d + sg * own)

    def at_rest(self, volts):
        """(F0, K_e, G) for DC voltages `volts` (electrode order): the static force at
        rest, the electrostatic stiffness -Hess W and the force per feedback volt
        F = G (v_x, v_y), v_x on x1..x4 with signs (+, +, -, -), v_y likewise."""
        f0 = np.zeros(2)
        hess_w = np.zeros((2, 2))
        gain = np.zeros((2, 2))
        for k, v in enumerate(volts):
            f0 += 0.5 * v * v * self.grad[k]
            hess_w += 0.5 * v * v * self.hess[k]
            gain[:, 0 if k < 4 else 1] += v * self.FEEDBACK_SIGN[k % 4] * self.grad[k]
        return f0, -hess_w, gain


def voltage_table(v_dc, v_xx, v_yy, v_q):
    """The doc's voltage table, electrode order x1..x4, y1..y4."""
    a, b = v_dc + v_xx, v_dc + v_yy
    return [a + v_q, a - v_q, a - v_q, a + v_q, b + v_q, b - v_q, b - v_q, b + v_q]


# ---------------------------------------------------------------- the plant


def mismatch_matrix(h, alpha):
    c, s = math.cos(2 * alpha), math.sin(2 * alpha)
    return h * np.array([[c, s], [s, -c]])


def elements_of(z, omega_ref, omega_rate):
    """Demodulated variables (Cx, Sx, Cy, Sy) of the augmented state z against the
    reference z[4] = cos psi, z[5] = sin psi at frequency omega_ref.

    They are the osculating elements of the motion seen from inertial space (velocity
    v + Omega z x q), turned back into the device frame. That is what a low-pass over
    one carrier period of x 2cos(psi) etc. gives, to O((Omega/omega)^2): the pattern's
    own turning is then not mistaken for quadrature (device-frame velocity would show
    a false ellipticity of about 2 Omega/omega)."""
    c, s = z[4], z[5]
    vx = (z[2] - omega_rate * z[1]) / omega_ref
    vy = (z[3] + omega_rate * z[0]) / omega_ref
    return (z[0] * c - vx * s, z[0] * s + vx * c, z[1] * c - vy * s, z[1] * s + vy * c)


def derived(el):
    """E, Q, R, S, L of the doc's section 3 table."""
    cx, sx, cy, sy = el
    return (cx * cx + sx * sx + cy * cy + sy * sy, 2 * (cx * sy - cy * sx),
            cx * cx + sx * sx - cy * cy - sy * sy, 2 * (cx * cy + sx * sy),
            2 * (cx * sx + cy * sy))


def pattern_angle(el):
    _e, _q, r, s, _l = derived(el)
    return 0.5 * math.atan2(s, r)


def pattern_amplitude(el):
    e, _q, r, s, _l = derived(el)
    return math.sqrt(max(0.0, 0.5 * (e + math.hypot(r, s))))


class Plant:
    """2-DOF linear resonator in the rotating device frame, augmented state
    z = [x, y, vx, vy, cos psi, sin psi, fx, fy, dfx/dt, dfy/dt]; the electrode force f
    is held per step (df/dt stays 0 since the capture went per inner sample)."""

    def __init__(self, m, kn, h, alpha, Q, omega_rate):
        self.m, self.kn, self.omega_rate = m, kn, omega_rate
        self.k_mech = kn * np.eye(2) + mismatch_matrix(h, alpha)
        omega_n = math.sqrt(kn / m)
        damping = 0.0 if math.isinf(Q) else m * omega_n / Q
        coriolis = 2 * m * omega_rate * np.array([[0.0, -1.0], [1.0, 0.0]])
        self.c_mat = damping * np.eye(2) + coriolis
        self.centrifugal = m * omega_rate ** 2 * np.eye(2)
        self.z = np.zeros(10)
        self.z[4] = 1.0

    def matrix(self, k_extra, b_s, omega_ref):
        """A of dz/dt = A z with the loop efforts held: k_extra the added stiffness
        (electrostatic and quadrature loop), b_s the force on sin psi (energy loop)."""
        a = np.zeros((10, 10))
        a[0:2, 2:4] = np.eye(2)
        a[2:4, 0:2] = -(self.k_mech + k_extra - self.centrifugal) / self.m
        a[2:4, 2:4] = -self.c_mat / self.m
        a[2:4, 5] = b_s / self.m
        a[2:4, 6:8] = np.eye(2) / self.m
        a[4, 5], a[5, 4] = -omega_ref, omega_ref
        a[6:8, 8:10] = np.eye(2)
        return a


# ---------------------------------------------------------------- the front end


class Capture:
    """One StartCapture's phases, counted in inner samples."""

    def __init__(self, record_id, volts, axis, timing_s, record_s, rate_Hz):
        self.record_id, self.volts, self.axis = record_id, volts, axis
        settle, ramp, hold = timing_s
        self.lengths = {PH_SETTLE: int(round(settle * rate_Hz)), PH_RAMP: int(round(ramp * rate_Hz)),
                        PH_HOLD: int(round(hold * rate_Hz)),
                        PH_RECORD: max(1, int(round(record_s * rate_Hz)))}
        self.phase, self.k = PH_IDLE, 0
        self.sum = np.zeros(2)
        self.zero = np.zeros(2)
        self.samples = None
        self.release_n = 0


class FrontEnd:
    """The board's behaviour, one tick at a time (no I/O: frames go out via send)."""

    def __init__(self, cfg, send):
        self.cfg, self.send = cfg, send
        self.rate = cfg.inner_rate_Hz
        self.per_tick = int(round(cfg.inner_rate_Hz / cfg.loop_rate_Hz))
        if abs(self.per_tick * cfg.loop_rate_Hz - cfg.inner_rate_Hz) > 1e-6 * cfg.inner_rate_Hz:
            raise ValueError("inner rate must be a whole multiple of the loop rate")
        self.sub_n = max(1, min(cfg.substep_samples, self.per_tick))
        while self.per_tick % self.sub_n:
            self.sub_n -= 1
        h = cfg.h_rel * cfg.kn
        self.plant = Plant(cfg.m, cfg.kn, h, math.radians(cfg.alpha_deg), cfg.Q, cfg.rate_rad_s)
        self.plant.z[0] = cfg.x0_m
        self.elec = Electrodes(cfg.g_m, cfg.d_m, cfg.t_m, cfg.N, cfg.eps0)
        self.rng = np.random.default_rng(cfg.seed)
        self.n = 0
        self.mode, self.cap, self.record = MODE_SAFE, None, None
        self.mode_set_during_transfer = False
        self.dc = [0.0] * 8
        self.deadline_passed = False
        self.energy = {"a_ref": 0.0, "kp": 0.0, "ki": 0.0, "integ": 0.0, "u": 0.0}
        self.quad = {"on": False, "kp": 0.0, "ki": 0.0, "integ": 0.0, "u": 0.0}
        omega0 = cfg.pll_centre_Hz * 2 * math.pi if cfg.pll_centre_Hz > 0 else \
            math.sqrt(cfg.kn / cfg.m)
        self.pll = {"closed": False, "omega_c": omega0, "omega": omega0, "kp": 0.0, "ki": 0.0,
                    "integ": 0.0}
        self.timing = (cfg.settle_s, cfg.ramp_s, cfg.hold_s)
        self.iso = IsoTpSender(self.send_segment)
        self.segments_sent = 0
        self.flags_tick = 0
        self.lock_ok = False
        self.a_true = 0.0
        self.refused_pending = False
        self.last_cmd_raw = None
        self.counters = {"refused": 0, "commands": 0, "dc_frames": 0, "captures": 0,
                         "blocks_sent": 0, "blocks_resent": 0, "bad_frames": 0,
                         "segments_dropped": 0}
        self.log = []
        self.theta_true, self.theta_prev_mod, self.ideal = 0.0, None, 0.0
        self._static_cache = None
        self._phi_cache = {}
        self.update_static()
        self.el_loop = elements_of(self.plant.z, self.pll["omega"], self.cfg.rate_rad_s)
        self.el_tel = self.el_loop
        self.last_a = self.plant.matrix(self.k_e, np.zeros(2), self.pll["omega"])
        self.update_truth()

    def send_segment(self, frame):
        """One ISO-TP data frame; --drop-segment K loses the K-th (a test of the
        runner's RequestBlocks)."""
        k, self.segments_sent = self.segments_sent, self.segments_sent + 1
        if k in self.cfg.drop_segment:
            self.counters["segments_dropped"] += 1
            return
        self.send("isotp_data", frame)

    # ---- voltages and electrostatics

    def applied_dc(self):
        """DC voltages on the electrodes now: 0 V in Safe and after the deadline,
        clipped to the board's own limit."""
        if self.deadline_passed or (self.mode == MODE_SAFE and self.cap is None):
            return [0.0] * 8
        lim = self.cfg.board_voltage_limit_V
        return [max(-lim, min(lim, v)) for v in self.dc]

    def update_static(self):
        volts = tuple(self.applied_dc())
        if volts != self._static_cache:
            self._static_cache = volts
            self.f0, self.k_e, self.gain = self.elec.at_rest(volts)
            self._phi_cache = {}

    # ---- commands (docs/frontend.md section 4)

    def refuse(self, why):
        self.refused_pending = True
        self.counters["refused"] += 1
        self.log.append({"t_s": self.time_s(), "refused": why})
        return False

    def on_fe_command(self, raw):
        if raw == self.last_cmd_raw:
            return True  # the same command re-sent (same seq, same bytes): already applied
        self.last_cmd_raw = raw
        cmd = decode_command(raw)
        self.counters["commands"] += 1
        self.log.append({"t_s": self.time_s(), "fe_command": cmd["code"], "arg_u8": cmd["arg_u8"],
                         "args": [float(a) for a in cmd["args"]]})
        if not all(math.isfinite(a) for a in cmd["args"]):
            return self.refuse("non-finite argument")
        handler = {FE_SET_MODE: self.cmd_set_mode, FE_SET_ENERGY: self.cmd_energy,
                   FE_SET_QUAD: self.cmd_quad, FE_SET_PLL: self.cmd_pll,
                   FE_SET_CAPTURE_TIMING: self.cmd_timing, FE_START_CAPTURE: self.cmd_capture,
                   FE_REQUEST_BLOCKS: self.cmd_request_blocks}.get(cmd["code"])
        if handler is None:
            return self.refuse("unknown code %d" % cmd["code"])
        return handler(cmd["arg_u8"], cmd["args"])

    def cmd_set_mode(self, arg, _args):
        if arg not in (MODE_SAFE, MODE_HOLD, MODE_RUN):
            return self.refuse("SetMode %d" % arg)
        if self.cap is not None and self.cap.phase != PH_TRANSFER:
            self.cap = None  # a new mode ends a capture in progress
        if self.cap is not None:
            self.mode_set_during_transfer = True
        if arg == MODE_RUN and self.mode != MODE_RUN:
            self.energy.update(integ=0.0, u=0.0)  # section 4: reset on entering Run
            self.quad.update(integ=0.0, u=0.0)
        self.mode = arg
        self.update_static()
        return True

    def cmd_energy(self, _arg, args):
        a_ref, kp, ki = args
        if a_ref < 0 or kp < 0 or ki < 0 or a_ref > self.cfg.d_m:
            return self.refuse("SetEnergyLoop %r" % (args,))
        self.energy.update(a_ref=a_ref, kp=kp, ki=ki, integ=0.0, u=0.0)
        return True

    def cmd_quad(self, arg, args):
        _unused, kp, ki = args
        if arg not in (0, 1) or kp < 0 or ki < 0:
            return self.refuse("SetQuadLoop %d %r" % (arg, args))
        self.quad.update(on=bool(arg), kp=kp, ki=ki, integ=0.0, u=0.0)
        return True

    def cmd_pll(self, _arg, args):
        centre_Hz, bandwidth_Hz, _unused = args
        sub_rate = self.rate / self.sub_n
        if not (0 < centre_Hz < self.rate / 2) or not (0 < bandwidth_Hz <= sub_rate / 20):
            return self.refuse("SetPll %r" % (args,))
        wn = 2 * math.pi * bandwidth_Hz
        omega_c = 2 * math.pi * centre_Hz
        self.pll.update(closed=True, omega_c=omega_c, omega=omega_c, kp=2 * 0.7071 * wn,
                        ki=wn * wn, integ=0.0)
        return True

    def cmd_timing(self, _arg, args):
        if any(a < 0 or a > 10.0 for a in args):
            return self.refuse("SetCaptureTiming %r" % (args,))
        self.timing = tuple(args)
        return True

    def cmd_capture(self, arg, args):
        volts, axis, record_s = args
        n = record_s * self.rate
        if not 1 <= arg <= 255 or not 0 <= volts <= self.cfg.bus_voltage_limit_V \
                or not (0 < record_s <= 10.0) or n < 1 \
                or math.ceil(n * 8 / self.cfg.block_bytes) + 1 > 65535:
            return self.refuse("StartCapture %d %r" % (arg, args))
        self.cap = Capture(arg, volts, axis, self.timing, record_s, self.rate)
        self.mode_set_during_transfer = False
        self.counters["captures"] += 1
        self.update_static()
        return True

    def cmd_request_blocks(self, arg, args):
        first, count, _unused = args
        if self.record is None or arg != self.record["id"] or first != int(first) \
                or count != int(count) or first < 0 or count < 1 \
                or first >= len(self.record["blocks"]):
            return self.refuse("RequestBlocks %d %r" % (arg, args))
        if self.iso.waiting_fc_since is not None and self.iso.index == 1:
            self.iso.frames, self.iso.waiting_fc_since = None, None  # its first frame was lost
        last = min(len(self.record["blocks"]), int(first) + int(count))
        for index in range(int(first), last):
            self.iso.queue.append(self.record["blocks"][index])
            self.counters["blocks_resent"] += 1
        return True

    def on_dc_voltages(self, frame):
        volts_wire = decode_dc_voltages(frame, self.cfg.voltage_lsb_V)["volts_wire"]
        self.counters["dc_frames"] += 1
        if any(abs(v) > self.cfg.bus_voltage_limit_V for v in volts_wire):
            return self.refuse("DcVoltages beyond the bus limit")
        volts = [0.0] * 8
        for slot, electrode in enumerate(self.cfg.drive_map):
            volts[electrode] = volts_wire[slot]
        self.dc = volts
        self.log.append({"t_s": self.time_s(), "dc_V": [round(v, 6) for v in volts]})
        self.update_static()
        return True

    def time_s(self):
        return self.n / self.rate

    # ---- the loops (run at the sub-step rate, from the previous sub-step's variables)

    def run_active(self):
        return self.mode == MODE_RUN and self.cap is None and not self.deadline_passed

    def energy_effort(self, e_sq, dt):
        loop = self.energy
        if not self.run_active() or loop["a_ref"] <= 0:
            loop["u"] = 0.0
            return 0.0, False
        err = loop["a_ref"] - math.sqrt(e_sq)
        u = loop["kp"] * err + loop["ki"] * loop["integ"]
        lim = self.cfg.feedback_limit_V
        saturated = abs(u) > lim
        if saturated:
            u = math.copysign(lim, u)
        else:
            loop["integ"] += err * dt
        loop["u"] = u
        return u, saturated

    def quad_effort(self, e_sq, q_val, dt):
        loop = self.quad
        if not self.run_active() or not loop["on"]:
            loop["u"] = 0.0
            return 0.0, False
        eps = q_val / e_sq if e_sq > self.cfg.min_amplitude_m ** 2 else 0.0
        u = -(loop["kp"] * eps + loop["ki"] * loop["integ"])
        lim = self.cfg.feedback_limit_V / max(math.sqrt(e_sq), self.cfg.min_amplitude_m)
        saturated = abs(u) > lim
        if saturated:
            u = math.copysign(lim, u)
        else:
            loop["integ"] += eps * dt
        loop["u"] = u
        return u, saturated

    def pll_step(self, dt):
        pll = self.pll
        e_sq, _q, _r, _s, l_val = derived(self.el_loop)
        if not pll["closed"] or self.cap is not None or e_sq <= self.cfg.min_amplitude_m ** 2:
            self.lock_ok = False
            return
        cx, sx, cy, sy = self.el_loop
        delta = -0.5 * math.atan2(l_val, cx * cx + cy * cy - sx * sx - sy * sy)
        pll["integ"] += delta * dt
        pll["omega"] = pll["omega_c"] + pll["kp"] * delta + pll["ki"] * pll["integ"]
        if abs(l_val) >= 0.05 * e_sq or e_sq < 25e-18:
            self.lock_ok = False  # section 4: |L/E| < 0.05 throughout the tick, sqrt(E) >= 5 nm

    def loop_matrix(self, dt):
        """A for the next sub-step, the efforts computed and held (flags updated)."""
        e_sq, q_val, r_val, s_val, _l = derived(self.el_loop)
        theta = 0.5 * math.atan2(s_val, r_val)
        along = np.array([math.cos(theta), math.sin(theta)])
        across = np.array([-math.sin(theta), math.cos(theta)])
        # theta is only known mod pi: the drive's sign follows the in-phase (cos psi)
        # part of the motion, so that it stays in phase with the velocity across the
        # +-90 deg wrap (else it damps for every other half turn).
        drive = -along if along @ np.array([self.el_loop[0], self.el_loop[2]]) < 0 else along
        u_e, sat_e = self.energy_effort(e_sq, dt)
        u_q, sat_q = self.quad_effort(e_sq, q_val, dt)
        self.flags_tick |= (ST_E_SAT if sat_e else 0) | (ST_Q_SAT if sat_q else 0)
        # Shaped by trace(G)/2 G^-1 (section 4): the force G v is then the table's
        # direction at the mean force per volt trace(G)/2, whatever A - B the trim needs.
        shaped = self.shaped_gain()
        k_extra = self.k_e - u_q * shaped * np.outer(across, along)
        b_s = -u_e * shaped * drive
        return self.plant.matrix(k_extra, b_s, self.pll["omega"])

    def shaped_gain(self):
        """trace(G)/2, the force per volt of the shaped loops (0 when G is singular:
        no bias, no linear force)."""
        if abs(np.linalg.det(self.gain)) <= 1e-12 * max(np.abs(self.gain).max(), 1e-300) ** 2:
            return 0.0
        return 0.5 * float(np.trace(self.gain))

    def transition(self, a, n):
        key = (a.tobytes(), n)
        phi = self._phi_cache.get(key)
        if phi is None:
            if len(self._phi_cache) > 16:
                self._phi_cache = {}
            phi = expm(a * (n / self.rate))
            self._phi_cache[key] = phi
        return phi

    def check_stop(self):
        if max(abs(self.plant.z[0]), abs(self.plant.z[1])) >= self.cfg.d_m:
            self.flags_tick |= ST_STOP_HIT | ST_CLIPPED
            self.plant.z[0:2] = np.clip(self.plant.z[0:2], -self.cfg.d_m, self.cfg.d_m)
            self.plant.z[2:4] = 0.0

    def tick_loops(self):
        dt_sub = self.sub_n / self.rate
        self.lock_ok = True
        for _ in range(self.per_tick // self.sub_n):
            self.pll_step(dt_sub)
            a = self.loop_matrix(dt_sub)
            self.plant.z[6:8], self.plant.z[8:10] = self.f0, 0.0
            self.plant.z = self.transition(a, self.sub_n) @ self.plant.z
            self.n += self.sub_n
            self.el_loop = elements_of(self.plant.z, self.pll["omega"], self.cfg.rate_rad_s)
            self.check_stop()
        self.last_a = a

    # ---- capture (docs/frontend.md section 5), one inner sample at a time

    def enter_phase(self, phase):
        cap = self.cap
        cap.phase, cap.k = phase, 0
        if phase == PH_RAMP:
            n_settle = cap.lengths[PH_SETTLE]
            cap.zero = cap.sum / n_settle if n_settle else np.zeros(2)
        elif phase == PH_RECORD:
            cap.release_n = self.n
            cap.samples = np.zeros((cap.lengths[PH_RECORD], 2))
        elif phase == PH_TRANSFER:
            self.finish_record()

    def deflection_volts(self, ratio):
        """DC voltages plus section 5's deflection at ramp ratio r: v sqrt(r |cos axis|)
        on x1, x2 (x3, x4 when cos axis < 0), v sqrt(r |sin axis|) on y1, y2 (or y3, y4)."""
        cap = self.cap
        volts = list(self.applied_dc())
        c, s = math.cos(cap.axis), math.sin(cap.axis)
        for base, comp in ((0, c), (4, s)):
            extra = cap.volts * math.sqrt(ratio * abs(comp))
            pair = (base, base + 1) if comp >= 0 else (base + 2, base + 3)
            for k in pair:
                volts[k] += extra
        lim = self.cfg.board_voltage_limit_V
        return [max(-lim, min(lim, v)) for v in volts]

    def capture_matrix(self):
        """A and the static force for the current capture sample. The deflection's
        voltages change the force and the electrostatic stiffness alike; both are
        taken at rest (the linearisation), at the middle of the sample during the ramp."""
        cap = self.cap
        if cap.phase not in (PH_RAMP, PH_HOLD):
            return self.plant.matrix(self.k_e, np.zeros(2), self.pll["omega"]), self.f0, True
        n_ramp = cap.lengths[PH_RAMP]
        ratio = 1.0 if cap.phase == PH_HOLD else (cap.k + 0.5) / n_ramp
        f0, k_e, _gain = self.elec.at_rest(self.deflection_volts(ratio))
        return self.plant.matrix(k_e, np.zeros(2), self.pll["omega"]), f0, cap.phase == PH_HOLD

    def finish_record(self):
        cap = self.cap
        release_ns = int(round(cap.release_n * 1e9 / self.rate))
        blocks = record_blocks(cap.record_id, cap.samples, self.rate, release_ns, cap.zero,
                               self.cfg.block_bytes)
        self.record = {"id": cap.record_id, "blocks": blocks}
        self.iso.queue.extend(blocks)
        self.counters["blocks_sent"] += len(blocks)
        self.log.append({"t_s": self.time_s(), "record": cap.record_id,
                         "samples": len(cap.samples), "blocks": len(blocks),
                         "volts": cap.volts, "axis_rad": cap.axis,
                         "x0_m": float(cap.samples[0, 0]), "y0_m": float(cap.samples[0, 1]),
                         "zero_m": [float(v) for v in cap.zero], "release_ns": release_ns})

    def tick_capture(self):
        cap, noise = self.cap, self.cfg.noise_m
        left = self.per_tick
        while left:
            while cap.phase != PH_TRANSFER and cap.k >= cap.lengths.get(cap.phase, 0):
                self.enter_phase(cap.phase + 1)
            a, f0, constant = self.capture_matrix()
            self.plant.z[6:8], self.plant.z[8:10] = f0, 0.0
            if cap.phase == PH_TRANSFER:
                self.plant.z = self.transition(a, left) @ self.plant.z
                self.n += left
                break
            xy = self.plant.z[0:2] + (self.rng.normal(0.0, noise, 2) if noise > 0 else 0.0)
            if cap.phase == PH_SETTLE:
                cap.sum += xy
            elif cap.phase == PH_RECORD:
                cap.samples[cap.k] = xy - cap.zero
            phi = self.transition(a, 1) if constant else expm(a / self.rate)
            self.plant.z = phi @ self.plant.z
            cap.k += 1
            self.n += 1
            left -= 1
            self.check_stop()
        self.last_a = a
        self.el_loop = elements_of(self.plant.z, self.pll["omega"], self.cfg.rate_rad_s)

    # ---- one tick and its telemetry

    def tick(self):
        """Advances the device by one tick (not real-time safe: a test peer)."""
        self.update_static()
        if self.cap is not None:
            self.tick_capture()
        else:
            self.tick_loops()
        self.iso.poll(self.time_s())
        if self.cap is not None and self.cap.phase == PH_TRANSFER and not self.iso.busy():
            self.cap = None
            if not self.mode_set_during_transfer:
                self.mode = MODE_HOLD
                self.energy.update(a_ref=0.0, integ=0.0, u=0.0)
                self.quad.update(on=False, integ=0.0, u=0.0)
            self.update_static()
        # Section 3: the values refer to device_time_ns minus n inner samples,
        # n = floor(f_inner / f_ref) (two cascaded one-period averages).
        n_back = math.floor(self.rate * 2 * math.pi / self.pll["omega"])
        back = expm(-self.last_a * (n_back / self.rate)) @ self.plant.z
        self.el_tel = elements_of(back, self.pll["omega"], self.cfg.rate_rad_s)
        self.update_truth()

    def update_truth(self):
        el = elements_of(self.plant.z, self.pll["omega"], self.cfg.rate_rad_s)
        theta = pattern_angle(el)
        if self.theta_prev_mod is not None:
            step = (theta - self.theta_prev_mod + math.pi / 2) % math.pi - math.pi / 2
            self.theta_true += step
        else:
            self.theta_true = theta
        self.theta_prev_mod = theta
        self.a_true = pattern_amplitude(el)
        self.ideal = -self.cfg.rate_rad_s * self.time_s()

    def phase_now(self):
        return PH_IDLE if self.cap is None else self.cap.phase

    def ticks_per_frame(self):
        return self.cfg.transfer_telemetry_every if self.iso.busy() else 1

    def status_bits(self):
        bits = self.flags_tick
        if self.deadline_passed:
            bits |= ST_DEADLINE
        if self.lock_ok and self.cap is None:
            bits |= ST_PLL_LOCKED
        if self.refused_pending:
            bits |= ST_REFUSED
        if self.record is not None and (self.cap is None or self.cap.phase == PH_TRANSFER):
            bits |= ST_RECORD_READY
        return bits

    def telemetry(self, seq):
        """The FeTelemetry frame for the state now; clears the one-tick flags."""
        spc = self.rate * 2 * math.pi / self.pll["omega"]
        sigma = self.cfg.noise_m * math.sqrt(2.0 / max(spc, 1.0))
        el = [v + (self.rng.normal(0.0, sigma) if sigma > 0 else 0.0) for v in self.el_tel]
        mode = MODE_CAPTURE if self.cap is not None else self.mode
        rec_id = self.cap.record_id if self.cap is not None else \
            (self.record["id"] if self.record else 0)
        frame = encode_telemetry(seq, self.status_bits(), int(round(self.n * 1e9 / self.rate)),
                                 el, self.pll["omega"], self.energy["u"], self.quad["u"],
                                 mode, self.phase_now(), rec_id)
        self.refused_pending = False
        self.flags_tick = 0
        return frame


# ---------------------------------------------------------------- the bus node (lockstep)


class Node:
    """The front end on the UDP bus, paced in lockstep: telemetry n goes out, the board
    advances (one tick, or transfer_telemetry_every ticks while blocks are being sent)
    when the AngleRate answering n arrives, and re-sends n every resend_s until then."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.ids = dict(DEFAULT_IDS)
        self.ids.update(cfg.ids)
        self.by_id = {v: k for k, v in self.ids.items()}
        self.bus = UdpBus(cfg.host, cfg.ports[0], cfg.ports[1:], cfg.brs)
        self.fe = FrontEnd(cfg, self.send)
        self.seq, self.cmd_seq, self.frame, self.sent_wall = 0, 0, None, 0.0
        self.truth = {}
        self.angles, self.params, self.states, self.angle_outputs = [], [], [], []
        self.last_runner_wall = time.monotonic()
        self.runner_seen = False
        self.operate_t0, self.stop_sent_at, self.stop_seen_at = None, None, None
        self.resends, self.bad_frames, self.flow_controls = 0, 0, []
        self.faulted = False

    def send(self, name, data):
        self.bus.send(self.ids[name], data)

    def send_command(self, code, arg_u8=0, args=(0.0, 0.0, 0.0)):
        self.send("command", encode_command(self.cmd_seq, code, arg_u8, args))
        self.cmd_seq = (self.cmd_seq + 1) & 0xFF

    def send_telemetry(self):
        self.frame = self.fe.telemetry(self.seq)
        fe = self.fe
        self.truth[self.seq & 0xFFFF] = (fe.time_s(), fe.theta_true, fe.ideal, fe.a_true,
                                         fe.mode, fe.phase_now())
        self.send("fe_telemetry", self.frame)
        self.sent_wall = time.monotonic()
        if self.cfg.truth_every and self.seq % self.cfg.truth_every == 0:
            self.send("device_truth", encode_device_truth(
                self.seq, int(round(fe.n * 1e9 / fe.rate)), fe.theta_true, fe.ideal,
                self.cfg.rate_rad_s, fe.a_true))

    def runner_frame(self):
        self.last_runner_wall = time.monotonic()
        self.runner_seen = True

    def valid(self, name, data):
        if name in ("isotp_data", "isotp_fc"):
            return 1 <= len(data) <= 64
        return len(data) == EXPECTED_LEN.get(name, len(data)) and check_ok(data)

    def dispatch(self, can_id, data):
        """Handles one received frame; True when it answers the newest telemetry."""
        name = self.by_id.get(can_id)
        if name is None or name in ("fe_telemetry", "device_truth", "isotp_data"):
            return False  # ours (other boards), or nobody's
        if not self.valid(name, data):
            self.bad_frames += 1
            return False
        if name == "fe_command":
            self.runner_frame()
            self.fe.on_fe_command(bytes(data))
        elif name == "dc_voltages":
            self.runner_frame()
            self.fe.on_dc_voltages(bytes(data))
        elif name == "isotp_fc":
            self.runner_frame()
            self.flow_controls.append(list(data[:3]))
            self.fe.iso.on_flow_control(data)
        elif name == "angle_rate":
            self.runner_frame()
            return self.on_angle_rate(decode_angle_rate(data))
        elif name == "status":
            self.runner_frame()
            self.on_status(decode_status(data))
        elif name == "params":
            self.params.append(dict(decode_params(data), t_s=self.fe.time_s()))
            print("frontend: params %s" % json.dumps(self.params[-1]), flush=True)
        elif name == "angle":
            self.angle_outputs.append(decode_angle_output(data))
        elif name == "command":
            if decode_command(data)["code"] == CMD_STOP and self.stop_seen_at is None:
                self.stop_seen_at = time.monotonic()
        return False

    def on_status(self, status):
        if status["state"] == 4 and self.cfg.stop_on_fault and self.stop_sent_at is None:
            self.send_command(CMD_STOP)  # FAULT ends the run: nothing left to test
            self.stop_sent_at = time.monotonic()
            self.faulted = True
        if not self.states or self.states[-1]["state"] != status["state"]:
            self.states.append({"state": status["state"], "fault_code": status["fault_code"],
                                "t_s": self.fe.time_s()})
            print("frontend: runner state %d (fault %d) at device %.6f s"
                  % (status["state"], status["fault_code"], self.fe.time_s()), flush=True)

    def on_angle_rate(self, ar):
        truth = self.truth.get(ar["answers_seq"])
        if truth is not None:
            t_s, theta, ideal, a_true, mode, phase = truth
            self.angles.append({"seq": ar["answers_seq"], "t_s": t_s, "flags": ar["flags"],
                                "phi": ar["phi"], "rate": ar["rate"], "age_s": ar["age_s"],
                                "theta_true": theta,
                                "ideal": ideal, "a_true": a_true, "mode": mode, "phase": phase})
            if ar["flags"] & 0x01 and self.operate_t0 is None:
                self.operate_t0 = t_s
                print("frontend: AngleRate valid from device %.6f s" % t_s, flush=True)
        return ar["answers_seq"] == (self.seq & 0xFFFF)

    def after_advance(self):
        """Ends OPERATE with Command Stop after operate_s device seconds of it."""
        cfg = self.cfg
        if cfg.send_start and self.seq == cfg.start_after_ticks:
            self.send_command(CMD_START_CALIBRATION)
        if self.operate_t0 is not None and self.stop_sent_at is None and cfg.operate_s > 0 \
                and self.fe.time_s() - self.operate_t0 >= cfg.operate_s:
            self.send_command(CMD_STOP)
            self.stop_sent_at = time.monotonic()
            print("frontend: sent Stop at device %.6f s" % self.fe.time_s(), flush=True)

    def finished(self, now):
        stop = self.stop_sent_at or self.stop_seen_at
        if stop is None:
            return False
        quiet = now - self.last_runner_wall > self.cfg.linger_s
        return quiet or now - stop > 10.0 * self.cfg.linger_s + 5.0

    def update_deadline(self, now):
        late = self.runner_seen and now - self.last_runner_wall > self.cfg.deadline_s
        if late != self.fe.deadline_passed:
            self.fe.deadline_passed = late
            self.fe.update_static()

    def run(self):
        """Serves until Stop (sent or seen) and the runner falls quiet; exit code."""
        start = time.monotonic()
        self.send_telemetry()
        while True:
            now = time.monotonic()
            frames = self.bus.receive(max(0.0, min(self.sent_wall + self.cfg.resend_s - now,
                                                   0.05)))
            answered = False
            for can_id, data, _fd in frames:
                answered |= self.dispatch(can_id & ~CAN_EFF_FLAG, data)
            now = time.monotonic()
            self.update_deadline(now)
            if answered:
                for _ in range(self.fe.ticks_per_frame()):
                    self.fe.tick()
                self.seq += 1
                self.send_telemetry()
                self.after_advance()
            elif now - self.sent_wall > self.cfg.resend_s:
                self.send("fe_telemetry", self.frame)
                self.sent_wall = now
                self.resends += 1
            if self.finished(now):
                return 4 if self.faulted else 0
            if now - start > self.cfg.max_wall_s:
                print("frontend: gave up after %.0f wall seconds" % self.cfg.max_wall_s,
                      flush=True)
                return 3

    def summary(self):
        cfg = self.cfg
        return {"device": {"m_kg": cfg.m, "kn_N_per_m": cfg.kn, "h_N_per_m": cfg.h_rel * cfg.kn,
                           "h_rel": cfg.h_rel, "alpha_deg": cfg.alpha_deg, "Q": cfg.Q,
                           "rate_rad_per_s": cfg.rate_rad_s},
                "electrodes": {"g_m": cfg.g_m, "d_m": cfg.d_m, "t_m": cfg.t_m, "N": cfg.N},
                "ticks": self.seq, "device_time_s": self.fe.time_s(), "resends": self.resends,
                "bad_frames": self.bad_frames, "bad_datagrams": self.bus.bad_datagrams,
                "counters": self.fe.counters, "isotp_aborted": self.fe.iso.aborted,
                "flow_controls": self.flow_controls[:4], "n_flow_controls": len(self.flow_controls),
                "log": self.fe.log, "params": self.params, "states": self.states,
                "operate_t0_s": self.operate_t0, "stop_sent": self.stop_sent_at is not None,
                "angles": self.angles, "angle_outputs": len(self.angle_outputs)}


# ---------------------------------------------------------------- command line


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add = p.add_argument
    add("--ports", required=True, help="OWN,RUNNER[,OTHER...] UDP ports")
    add("--host", default="127.0.0.1")
    add("--m", type=float, default=4.1e-10, help="modal mass, kg")
    add("--kn", type=float, default=1.55, help="k_n, N/m")
    add("--h-rel", type=float, default=0.10, help="h / k_n")
    add("--alpha-deg", type=float, default=10.0)
    add("--Q", type=float, default=10000.0)
    add("--rate-rad-s", type=float, default=300.0, help="rotation rate Omega")
    add("--x0-m", type=float, default=0.0, help="initial deflection along x")
    add("--g-m", type=float, default=1200e-6)
    add("--d-m", type=float, default=2e-6)
    add("--t-m", type=float, default=2e-6)
    add("--N", type=float, default=52.0)
    add("--eps0", type=float, default=8.854e-12)
    add("--noise-m", type=float, default=1e-9, help="read-out noise per inner sample")
    add("--seed", type=int, default=1)
    add("--loop-rate-Hz", type=float, default=2000.0, help="tick rate")
    add("--inner-rate-Hz", type=float, default=200000.0)
    add("--substep-samples", type=int, default=10, help="inner samples per loop update")
    add("--block-bytes", type=int, default=2048)
    add("--transfer-telemetry-every", type=int, default=10)
    add("--voltage-lsb-V", type=float, default=1e-6)
    add("--bus-voltage-limit-V", type=float, default=50.0)
    add("--board-voltage-limit-V", type=float, default=20.0)
    add("--feedback-limit-V", type=float, default=5.0)
    add("--drive-map", default="0,1,2,3,4,5,6,7")
    add("--settle-s", type=float, default=0.0005)
    add("--ramp-s", type=float, default=0.003)
    add("--hold-s", type=float, default=0.001)
    add("--pll-centre-Hz", type=float, default=0.0, help="before SetPll (0: nominal)")
    add("--min-amplitude-m", type=float, default=1e-9)
    add("--resend-s", type=float, default=0.1)
    add("--deadline-s", type=float, default=0.5)
    add("--operate-s", type=float, default=0.1, help="send Stop after this much OPERATE")
    add("--send-start", action="store_true", help="send Command StartCalibration")
    add("--start-after-ticks", type=int, default=1)
    add("--truth-every", type=int, default=0)
    add("--linger-s", type=float, default=1.0)
    add("--keep-on-fault", dest="stop_on_fault", action="store_false",
        help="do not send Stop when the runner reports FAULT")
    add("--max-wall-s", type=float, default=600.0)
    add("--id", action="append", default=[], help="NAME=ID, e.g. fe_telemetry=0x130")
    add("--no-brs", dest="brs", action="store_false")
    add("--drop-segment", type=int, action="append", default=[],
        help="lose the K-th ISO-TP data frame sent (0-based; repeatable)")
    add("--json", help="write a summary here")
    cfg = p.parse_args(argv)
    cfg.ports = [int(v) for v in cfg.ports.split(",")]
    cfg.drive_map = [int(v) for v in cfg.drive_map.split(",")]
    cfg.ids = {k: int(v, 0) for k, v in (item.split("=", 1) for item in cfg.id)}
    if len(cfg.ports) < 2 or sorted(cfg.drive_map) != list(range(8)) \
            or any(k not in DEFAULT_IDS for k in cfg.ids):
        p.error("--ports needs two ports; --drive-map a permutation of 0..7; --id a known name")
    return cfg


def main(argv):
    cfg = parse_args(argv)
    node = Node(cfg)
    print("frontend: listening on %d, peers %s" % (cfg.ports[0], cfg.ports[1:]), flush=True)
    rc = node.run()
    if cfg.json:
        with open(cfg.json, "w") as out:
            json.dump(node.summary(), out, indent=1)
    print("frontend: exit %d after %d ticks, device %.6f s, %d re-sends, %d refused"
          % (rc, node.seq, node.fe.time_s(), node.resends, node.fe.counters["refused"]),
          flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
