#!/usr/bin/python3
"""Offline checks of the independent front end (no gyro-rt): checks, frames, ISO-TP,
record blocks, the electrode model, the ring-down record (beat frequency and axis), the
loops' signs, command refusals, and a lockstep exchange with a scripted runner over UDP.
"""

import math
import os
import random
import socket
import struct
import sys
import threading
import time
import unittest
import zlib

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import independent_frontend as fe  # noqa: E402


def config(**overrides):
    args = ["--ports", "1,2"]
    cfg = fe.parse_args(args)
    for key, value in overrides.items():
        setattr(cfg, key, value)
    return cfg


def trim_voltages(cfg, v_dc=4.2):
    """Our own trim from the doc's capacitance model: equal diagonal, zero off-diagonal."""
    et = cfg.eps0 * cfg.t_m
    k_g = 4 * et * cfg.g_m / cfg.d_m ** 3
    k_n = 4 * et * cfg.N / cfg.d_m ** 2
    h, a2 = cfg.h_rel * cfg.kn, 2 * math.radians(cfg.alpha_deg)
    delta = 2 * h * math.cos(a2) / (4 * v_dc * k_g)
    v_q = -h * math.sin(a2) / (k_n * 2 * v_dc)
    return fe.voltage_table(v_dc, delta, -delta, v_q)


def send_cmd(board, code, arg_u8=0, args=(0.0, 0.0, 0.0), seq=[0]):
    seq[0] += 1
    return board.on_fe_command(fe.encode_command(seq[0], code, arg_u8, args))


def set_dc(board, volts):
    board.on_dc_voltages(fe.encode_dc_voltages(1, volts, board.cfg.voltage_lsb_V))


def run_capture(board, volts, axis, record_s, timing=(0.0005, 0.003, 0.001)):
    sent = []
    board.send = lambda name, frame: sent.append((name, frame))
    board.iso.send = lambda frame: sent.append(("isotp_data", frame))
    send_cmd(board, fe.FE_SET_CAPTURE_TIMING, 0, timing)
    assert send_cmd(board, fe.FE_START_CAPTURE, 3, (volts, axis, record_s))
    while board.record is None:
        board.tick()
    return board.cap.samples.copy(), sent


class Checks(unittest.TestCase):
    def test_crc16_check_value(self):
        self.assertEqual(fe.crc16_ccitt_false(b"123456789"), 0x29B1)

    def test_crc32_check_value_and_zlib(self):
        self.assertEqual(fe.crc32_ieee(b"123456789"), 0xCBF43926)
        data = bytes(random.Random(3).randrange(256) for _ in range(3000))
        self.assertEqual(fe.crc32_ieee(data), zlib.crc32(data))

    def test_frames_round_trip_and_check(self):
        frame = fe.encode_command(7, 6, 3, (1.5, 0.25, 0.02))
        self.assertEqual(len(frame), 20)
        self.assertTrue(fe.check_ok(frame))
        self.assertEqual(fe.decode_command(frame)["args"], (1.5, 0.25, 0.019999999552965164))
        bad = bytearray(frame)
        bad[5] ^= 1
        self.assertFalse(fe.check_ok(bytes(bad)))
        tel = fe.encode_telemetry(65535, 0x0110, 123456789, (1e-7, 0, 0, 0), 61000.0, 0.1,
                                  -2.0, 3, 4, 9)
        self.assertEqual(len(tel), 48)
        d = fe.decode_telemetry(tel)
        self.assertEqual((d["seq"], d["status"], d["t_ns"], d["mode"], d["phase"],
                          d["record_id"]), (65535, 0x0110, 123456789, 3, 4, 9))
        self.assertEqual(len(fe.encode_angle_rate(1, 1, 2, 0.5, 300.0)), 16)
        self.assertEqual(len(fe.encode_dc_voltages(1, [1.0] * 8, 1e-6)), 48)
        self.assertEqual(len(fe.encode_device_truth(1, 5, 0.1, 0.2, 300.0, 1e-7)), 32)

    def test_cannelloni_v2_layout(self):
        dgram = fe.pack_datagram(5, [(0x130, bytes(range(48)))])
        self.assertEqual(dgram[:5], bytes([2, 0, 5, 0, 1]))
        self.assertEqual(dgram[5:9], struct.pack(">I", 0x130))
        self.assertEqual(dgram[9], 48 | 0x80)
        self.assertEqual(dgram[10], 0x01)
        seq, frames = fe.unpack_datagram(dgram)
        self.assertEqual((seq, frames), (5, [(0x130, bytes(range(48)), True)]))
        with self.assertRaises(ValueError):
            fe.unpack_datagram(dgram[:-1])


class IsoTp(unittest.TestCase):
    def test_segmentation_round_trips(self):
        for n in (1, 7, 8, 44, 62, 63, 64, 2060, 4095, 4096, 9000):
            message = bytes(random.Random(n).randrange(256) for _ in range(n))
            frames = fe.isotp_segments(message)
            self.assertTrue(all(len(f) == 64 for f in frames))
            rx, out = fe.IsoTpReceiver(), None
            for frame in frames:
                kind, value = rx.feed(frame)
                if kind == "message":
                    out = value
            self.assertEqual(out, message, n)
            used = 2 + n if 8 <= n <= 62 else None
            if used:
                self.assertEqual(frames[0][used:], bytes([0xCC]) * (64 - used))

    def test_stmin_encoding(self):
        self.assertAlmostEqual(fe.stmin_seconds(0xF6), 600e-6)
        self.assertAlmostEqual(fe.stmin_seconds(0x05), 5e-3)
        self.assertAlmostEqual(fe.stmin_seconds(0x80), 0.127)

    def test_sender_waits_for_flow_control_and_paces_in_device_time(self):
        sent = []
        tx = fe.IsoTpSender(sent.append)
        tx.queue.append(bytes(200))  # FF + 3 CFs
        tx.poll(0.0)
        self.assertEqual(len(sent), 1)
        tx.poll(1.0)
        self.assertEqual(len(sent), 1)  # no flow control yet
        tx.on_flow_control(bytes([0x30, 0, 0xF6]) + bytes(5))
        tx.poll(1.0)
        self.assertEqual(len(sent), 2)
        tx.poll(1.0005)
        self.assertEqual(len(sent), 2)
        tx.poll(1.0006)
        tx.poll(1.0012)
        self.assertEqual(len(sent), 4)
        self.assertFalse(tx.busy())

    def test_block_size_asks_for_a_new_flow_control(self):
        sent = []
        tx = fe.IsoTpSender(sent.append)
        tx.queue.append(bytes(400))  # FF + 6 CFs
        tx.poll(0.0)
        tx.on_flow_control(bytes([0x30, 2, 0]))
        tx.poll(0.0)
        self.assertEqual(len(sent), 3)
        tx.on_flow_control(bytes([0x30, 0, 0]))
        tx.poll(0.0)
        self.assertEqual(len(sent), 7)


class Blocks(unittest.TestCase):
    def test_layout_and_crc(self):
        xy = np.arange(8000, dtype=float).reshape(4000, 2) * 1e-12
        blocks = fe.record_blocks(3, xy, 200000.0, 12345, (1e-9, -2e-9), 2048)
        self.assertEqual(len(blocks), 17)
        rec, index, count, header = fe.parse_block(blocks[0])
        self.assertEqual((rec, index, count, len(header)), (3, 0, 17, 32))
        magic, n, rate, t_ns, zx, zy = struct.unpack("<IIdQff", header)
        self.assertEqual((magic, n, rate, t_ns), (0x43525947, 4000, 200000.0, 12345))
        payload = b"".join(fe.parse_block(b)[3] for b in blocks[1:])
        self.assertEqual(len(payload), 32000)
        self.assertEqual(len(fe.parse_block(blocks[16])[3]), 32000 - 15 * 2048)
        got = np.frombuffer(payload, dtype="<f4").reshape(-1, 2)
        self.assertTrue(np.allclose(got, xy.astype(np.float32)))
        broken = bytearray(blocks[5])
        broken[20] ^= 0x40
        with self.assertRaises(ValueError):
            fe.parse_block(bytes(broken))


class ElectrodeModel(unittest.TestCase):
    def setUp(self):
        self.cfg = config()
        self.elec = fe.Electrodes(self.cfg.g_m, self.cfg.d_m, self.cfg.t_m, self.cfg.N,
                                  self.cfg.eps0)

    def force(self, volts, q):
        """+grad of 1/2 sum C V^2 by central differences of the exact capacitances."""
        out, step = np.zeros(2), 1e-10
        for axis in range(2):
            dq = np.zeros(2)
            dq[axis] = step
            w = [0.5 * sum(self.elec.capacitance(k, q + s * dq) * v * v
                           for k, v in enumerate(volts)) for s in (1, -1)]
            out[axis] = (w[0] - w[1]) / (2 * step)
        return out

    def test_gain_matches_the_doc(self):
        v_dc, v_xx, v_yy, v_q = 4.2, 0.7, -0.3, 1.1
        volts = fe.voltage_table(v_dc, v_xx, v_yy, v_q)
        f0, k_e, gain = self.elec.at_rest(volts)
        c = self.cfg
        a, b = v_dc + v_xx, v_dc + v_yy
        doc = 4 * c.eps0 * c.t_m / c.d_m ** 2 * np.array(
            [[c.g_m * a, -c.N * c.d_m * v_q], [-c.N * c.d_m * v_q, c.g_m * b]])
        self.assertTrue(np.allclose(gain, doc, rtol=1e-12, atol=0))
        self.assertTrue(np.allclose(f0, 0.0, atol=1e-20))

    def test_stiffness_is_minus_the_force_gradient(self):
        volts = fe.voltage_table(4.2, 1.6, -1.6, -6.8)
        _f0, k_e, _g = self.elec.at_rest(volts)
        step = 1e-9
        for axis in range(2):
            dq = np.zeros(2)
            dq[axis] = step
            grad = (self.force(volts, dq) - self.force(volts, -dq)) / (2 * step)
            self.assertTrue(np.allclose(-grad, k_e[:, axis], rtol=1e-4, atol=1e-9))

    def test_read_out_is_exact(self):
        q = np.array([3e-7, -2e-7])
        c = [self.elec.capacitance(k, q) for k in range(8)]
        x = self.cfg.d_m * (c[0] + c[1] - c[2] - c[3]) / sum(c[0:4])
        y = self.cfg.d_m * (c[4] + c[5] - c[6] - c[7]) / sum(c[4:8])
        self.assertAlmostEqual(x / q[0], 1.0, places=9)
        self.assertAlmostEqual(y / q[1], 1.0, places=9)


class Record(unittest.TestCase):
    def test_beat_frequency_and_axis(self):
        cfg = config(noise_m=0.0, rate_rad_s=0.0)
        board = fe.FrontEnd(cfg, lambda *a: None)
        set_dc(board, [4.2] * 8)
        send_cmd(board, fe.FE_SET_MODE, fe.MODE_HOLD)
        samples, _sent = run_capture(board, 2.0, 0.5, 0.02)
        # The bias softens both axes alike: omega is the biased frequency, and the exact
        # split comes from the eigenvalues of the total stiffness.
        k_total = board.plant.k_mech + board.k_e
        omega = math.sqrt((cfg.kn + board.k_e[0, 0]) / cfg.m)
        split_hz = cfg.h_rel * cfg.kn / (cfg.m * omega) / (2 * math.pi)
        lam = np.linalg.eigvalsh(k_total / cfg.m)
        exact_hz = (math.sqrt(lam[1]) - math.sqrt(lam[0])) / (2 * math.pi)
        self.assertLess(abs(exact_hz / split_hz - 1), 0.005)
        spec = np.abs(np.fft.rfft(samples[:, 0] * np.hanning(len(samples)), 1 << 18))
        freqs = np.fft.rfftfreq(1 << 18, 1 / cfg.inner_rate_Hz)
        peaks = [i for i in range(1, len(spec) - 1)
                 if spec[i] > spec[i - 1] and spec[i] > spec[i + 1] and spec[i] > 0.01 * spec.max()]
        top = sorted(peaks, key=lambda i: -spec[i])[:2]
        measured = abs(freqs[top[0]] - freqs[top[1]])
        self.assertLess(abs(measured / exact_hz - 1), 0.005, (measured, exact_hz))
        cov = np.cov(samples.T)
        w, v = np.linalg.eigh(cov)
        axis = math.degrees(math.atan2(v[1, 1], v[0, 1]))
        axis = (axis + 90) % 180 - 90
        self.assertLess(abs(axis - cfg.alpha_deg), 0.3, axis)
        self.assertGreater(abs(samples[0, 0]), 5e-8)

    def test_deflection_at_zero_bias(self):
        """Section 5: at 0 V DC, x1 and x2 at v pull with eps0 t g v^2/d^2 along x."""
        cfg = config(noise_m=0.0)
        board = fe.FrontEnd(cfg, lambda *a: None)
        volts = 5.0
        samples, _ = run_capture(board, volts, 0.0, 0.001, timing=(0.0005, 0.003, 0.002))
        force = cfg.eps0 * cfg.t_m * cfg.g_m * volts ** 2 / cfg.d_m ** 2
        softening = 2 * cfg.eps0 * cfg.t_m * cfg.g_m * volts ** 2 / cfg.d_m ** 3
        k = board.plant.k_mech - np.diag([softening, 0.0])
        expected = np.linalg.solve(k, [force, 0.0])
        self.assertLess(abs(samples[0, 0] / expected[0] - 1), 0.02, (samples[0], expected))
        self.assertLess(abs(samples[0, 1] / expected[1] - 1), 0.05, (samples[0], expected))


class Loops(unittest.TestCase):
    def test_trimmed_pattern_precesses_at_minus_omega(self):
        cfg = config(noise_m=0.0, x0_m=1e-7)
        board = fe.FrontEnd(cfg, lambda *a: None)
        send_cmd(board, fe.FE_SET_MODE, fe.MODE_HOLD)
        set_dc(board, trim_voltages(cfg))
        k_total = board.plant.k_mech + board.k_e
        omega = math.sqrt(k_total[0, 0] / cfg.m)
        g0 = board.shaped_gain()
        send_cmd(board, fe.FE_SET_PLL, 0, (omega / 2 / math.pi, 100.0, 0.0))
        send_cmd(board, fe.FE_SET_ENERGY, 0, (1e-7, 200 * 2 * cfg.m * omega / g0,
                                               2e4 * 2 * cfg.m * omega / g0))
        send_cmd(board, fe.FE_SET_QUAD, 1, (0.0, 2000 * cfg.m * omega / g0, 0.0))
        self.assertTrue(send_cmd(board, fe.FE_SET_MODE, fe.MODE_RUN))
        start = None
        for i in range(200):
            board.tick()
            if i == 40:
                start = (board.time_s(), board.theta_true)
        e_sq, q_val, _r, _s, _l = fe.derived(board.el_tel)
        rate = (board.theta_true - start[1]) / (board.time_s() - start[0])
        self.assertLess(abs(rate / -cfg.rate_rad_s - 1), 0.01, rate)
        self.assertLess(abs(q_val / e_sq), 0.01)
        self.assertLess(abs(math.sqrt(e_sq) / 1e-7 - 1), 0.02)
        self.assertTrue(board.status_bits() & fe.ST_PLL_LOCKED)


class Commands(unittest.TestCase):
    def test_refusals_set_the_status_bit_for_one_tick(self):
        board = fe.FrontEnd(config(), lambda *a: None)
        cases = [(9, 0, (0, 0, 0)), (fe.FE_SET_MODE, 3, (0, 0, 0)),
                 (fe.FE_SET_ENERGY, 0, (float("nan"), 0, 0)), (fe.FE_SET_PLL, 0, (0, 10, 0)),
                 (fe.FE_START_CAPTURE, 0, (1, 0, 0.01)), (fe.FE_REQUEST_BLOCKS, 1, (0, 1, 0)),
                 (fe.FE_SET_CAPTURE_TIMING, 0, (-1, 0, 0)), (fe.FE_SET_QUAD, 2, (0, 1, 1))]
        for code, arg, args in cases:
            self.assertFalse(send_cmd(board, code, arg, args), code)
            board.tick()
            self.assertTrue(fe.decode_telemetry(board.telemetry(0))["status"] & 0x0080)
            board.tick()
            self.assertFalse(fe.decode_telemetry(board.telemetry(1))["status"] & 0x0080)
        board.on_dc_voltages(fe.encode_dc_voltages(1, [51.0] + [0.0] * 7, 1e-6))
        self.assertTrue(fe.decode_telemetry(board.telemetry(2))["status"] & 0x0080)

    def test_request_blocks_resends_and_stops_at_the_last(self):
        board = fe.FrontEnd(config(noise_m=0.0), lambda *a: None)
        set_dc(board, [4.2] * 8)
        run_capture(board, 1.0, 0.0, 0.002)  # 400 samples: 2 blocks + header
        board.iso.queue.clear()
        board.iso.frames = None
        self.assertTrue(send_cmd(board, fe.FE_REQUEST_BLOCKS, 3, (1, 65535, 0)))
        self.assertEqual(len(board.iso.queue), 2)
        self.assertFalse(send_cmd(board, fe.FE_REQUEST_BLOCKS, 4, (0, 1, 0)))
        self.assertFalse(send_cmd(board, fe.FE_REQUEST_BLOCKS, 3, (0.5, 1, 0)))


class ScriptedRunner(threading.Thread):
    """A tiny runner over UDP: answers every telemetry, starts one capture, receives the
    record over ISO-TP (flow control STmin 600 us), asks for block 1 again, then Stop."""

    def __init__(self, own, peer):
        super().__init__(daemon=True)
        self.bus = fe.UdpBus("127.0.0.1", own, [peer])
        self.blocks, self.phases, self.answered, self.error = {}, set(), 0, None
        self.resent = False

    def run(self):
        try:
            self.serve()
        except Exception as exc:  # reported by the test
            self.error = exc

    def command(self, seq, code, arg=0, args=(0.0, 0.0, 0.0)):
        self.bus.send(0x060, fe.encode_command(seq, code, arg, args))

    def serve(self):
        rx, deadline, count = fe.IsoTpReceiver(), time.monotonic() + 60, None
        while time.monotonic() < deadline:
            for can_id, data, _fd in self.bus.receive(0.05):
                if can_id == 0x700:
                    kind, msg = rx.feed(data)
                    if kind == "flow_control":
                        self.bus.send(0x701, bytes([0x30, 0, 0xF6]) + bytes([0xCC]) * 5)
                    elif kind == "message":
                        rec, index, count, payload = fe.parse_block(msg)
                        self.blocks.setdefault(index, []).append(payload)
                elif can_id == 0x130:
                    tel = fe.decode_telemetry(data)
                    self.phases.add(tel["phase"])
                    self.on_telemetry(tel, count)
                    self.bus.send(0x222, fe.encode_angle_rate(tel["seq"], 0, tel["seq"], 0, 0))
                    self.answered += 1
                    if self.resent and len(self.blocks.get(1, [])) == 2 and tel["phase"] == 0:
                        return

    def on_telemetry(self, tel, count):
        if tel["seq"] == 1:
            self.bus.send(0x140, fe.encode_dc_voltages(1, [4.2] * 8, 1e-6))
            self.command(1, fe.FE_SET_MODE, fe.MODE_HOLD)
            self.command(2, fe.FE_SET_CAPTURE_TIMING, 0, (0.0005, 0.001, 0.0005))
            self.command(3, fe.FE_START_CAPTURE, 5, (1.0, 0.3, 0.004))
        if count is not None and len(self.blocks) == count and not self.resent:
            self.resent = True
            self.command(4, fe.FE_REQUEST_BLOCKS, 5, (1, 1, 0))


class Lockstep(unittest.TestCase):
    def test_capture_and_transfer_over_udp(self):
        ports = []
        for _ in range(2):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
            s.close()
        runner = ScriptedRunner(ports[1], ports[0])
        cfg = fe.parse_args(["--ports", "%d,%d" % (ports[0], ports[1]), "--noise-m", "0"])
        node = fe.Node(cfg)
        runner.start()
        node.send_telemetry()
        end = time.monotonic() + 60
        while runner.is_alive() and time.monotonic() < end:
            answered = False
            for can_id, data, _fd in node.bus.receive(0.05):
                answered |= node.dispatch(can_id, data)
            if answered:
                for _ in range(node.fe.ticks_per_frame()):
                    node.fe.tick()
                node.seq += 1
                node.send_telemetry()
        runner.join(1)
        runner.bus.sock.close()
        node.bus.sock.close()
        self.assertIsNone(runner.error)
        self.assertEqual(sorted(runner.blocks), [0, 1, 2, 3, 4])  # 800 samples: 4 blocks
        self.assertEqual(len(runner.blocks[1]), 2)
        self.assertEqual(runner.blocks[1][0], runner.blocks[1][1])
        self.assertTrue({1, 2, 3, 4, 5} <= runner.phases, runner.phases)
        header = struct.unpack("<IIdQff", runner.blocks[0][0])
        self.assertEqual(header[1], 800)
        x0 = np.frombuffer(runner.blocks[1][0], dtype="<f4")[0]
        axis_x = math.cos(0.3)
        self.assertGreater(x0 * axis_x, 1e-8)


if __name__ == "__main__":
    result = unittest.main(exit=False, testRunner=unittest.TextTestRunner(stream=sys.stdout)).result
    sys.exit(0 if result.wasSuccessful() else 1)
