#!/usr/bin/env python3
"""Writes the seed corpus of the fuzz targets (tests/fuzz/corpus/<target>/).

    /usr/bin/python3 tests/fuzz/make_corpus.py CODEC_VECTORS_LOG

CODEC_VECTORS_LOG is the output of tools/diag/codec_vectors (one real frame of every
type, encoded by the C++ codec, as a candump -L log).  The frames become inputs of
fuzz_codec (in its flags/id/len/data layout, see fuzz_codec.cpp) and fuzz_cannelloni
(cannelloni v2 datagrams); the log itself and hand-made lines seed fuzz_candump; small
records seed fuzz_csv_record; config/*.toml and tests/data/bad/*.toml seed fuzz_config.
Files are named by content, so rerunning is idempotent.
"""
import hashlib
import pathlib
import struct
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
CORPUS = HERE / "corpus"


def put(target, data):
    if isinstance(data, str):
        data = data.encode()
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    (d / ("seed-" + hashlib.sha1(data).hexdigest()[:12])).write_bytes(data)


def parse_frame(text):
    """(id, extended, fd, flags, data) of a candump frame 'ID#DATA' / 'ID##FDATA'."""
    ident, rest = text.split("#", 1)
    can_id = int(ident, 16)
    fd = rest.startswith("#")
    flags = int(rest[1], 16) if fd else 0
    data = bytes.fromhex(rest[2:] if fd else rest)
    return can_id, len(ident) == 8, fd, flags, data


def codec_input(can_id, extended, fd, flags, data, reseal=False, alternate=False):
    b0 = (0x01 if extended else 0) | (0x02 if fd else 0) | (0x04 if flags & 1 else 0) \
        | (0x08 if flags & 2 else 0) | (0x40 if reseal else 0) | (0x80 if alternate else 0)
    return bytes([b0]) + struct.pack("<I", can_id) + bytes([len(data)]) + data


def cannelloni(frames, seq=0):
    out = bytearray([2, 0, seq]) + struct.pack(">H", len(frames))
    for can_id, extended, fd, flags, data, rtr, err in frames:
        lid = can_id | (0x80000000 if extended else 0) | (0x40000000 if rtr else 0) \
            | (0x20000000 if err else 0)
        out += struct.pack(">I", lid) + bytes([len(data) | (0x80 if fd else 0)])
        if fd:
            out.append(flags)
        if not rtr:
            out += data
    return bytes(out)


def main():
    log = pathlib.Path(sys.argv[1]).read_text().splitlines()
    frames = [parse_frame(l.split()[2]) for l in log if l.strip()]

    for i, (can_id, ext, fd, flags, data) in enumerate(frames[:6]):
        put("fuzz_codec", codec_input(can_id, ext, fd, flags, data))
        put("fuzz_codec", codec_input(can_id, ext, fd, flags, data, reseal=True))
        # the same frame on the alternate bus (29-bit IDs 0x18DA0xxx)
        put("fuzz_codec", codec_input(0x18DA0000 | can_id, True, fd, flags, data, reseal=True,
                                      alternate=True))
    put("fuzz_codec", codec_input(0x050, False, False, 0, bytes(8)))  # classic, wrong len

    put("fuzz_cannelloni", cannelloni([f + (False, False) for f in frames[:1]]))
    put("fuzz_cannelloni", cannelloni([f + (False, False) for f in frames[1:3]], seq=7))
    put("fuzz_cannelloni", cannelloni([(0x123, False, False, 0, bytes([1, 2, 3]), False, False),
                                       (0x1ABCDEF, True, False, 0, bytes(8), False, False),
                                       (0x7FF, False, False, 0, bytes(4), True, False),
                                       (0x004, False, False, 0, bytes(8), False, True)], seq=255))
    put("fuzz_cannelloni", cannelloni([]))

    put("fuzz_candump", "\n".join(log[:3]) + "\n")
    put("fuzz_candump", "\n".join(log[6:]) + "\n")
    put("fuzz_candump", "(1700000000.000100) can0 123#DEADBEEF\n"
                        "(1700000000.000200) can0 12345678#de.ad.be.ef T\n"
                        "(1700000000.000300) can0 123#R\n"
                        "(1700000000.000400) can0 123#R8 R\n"
                        "(1700000000.000500) can0 20000080#0000000000000000\n"
                        "(1700000000.000600) can0 7FF#0011223344556677_C\r\n"
                        "\n"
                        "(1700000000.000700) vcan0 1FFFFFFF##3\n"
                        "(1700000000.000800) vcan0 000##0" + "00" * 64 + "\n")
    put("fuzz_candump", "(1700000000.000100) can0 123#DEADBEEF\nnot a line\n(17.1) x 1#")

    put("fuzz_csv_record", "t,x,y\n0,1e-7,0\n1e-6,9.9e-8,1e-9\n")
    put("fuzz_csv_record", "# bench export\n# sample_rate_hz=1000000\n# mass_kg=4.1e-10\n"
                           "# nominal_stiffness_N_per_m=1.55\n"
                           "t,x,y,omega\n0,1e-7,0,300\n1e-6,9.9e-8,1e-9,300\n2e-6,9.7e-8,2e-9,300.5\n")
    put("fuzz_csv_record", "t,x,y,omega,vx1,vx2,vx3,vx4,vy1,vy2,vy3,vy4,temp\n"
                           "0,1e-7,0,0,4.2,4.2,4.2,4.2,4.2,4.2,4.2,4.2,25\n"
                           "5e-6,+9.9e-8,-1e-9,0,4.2,4.2,4.2,4.2,4.2,4.2,4.2,4.2,25\n")
    put("fuzz_csv_record", "y, x ,t\r\n3,2,1\r\n6,5,4\r\n")

    for p in sorted((ROOT / "config").glob("*.toml")) + sorted((ROOT / "tests/data/bad").glob("*.toml")):
        put("fuzz_config", p.read_bytes())
    put("fuzz_config", "[bus]\nextended_ids = true\ncommand_id = 0x18DA0050\n"
                       "sense_map = [7,6,5,4,3,2,1,0]\nudp_ports = [1, 65535]\n")
    put("fuzz_config", "[device]\nh_N_per_m = 0.1\nalpha_deg = 5\ntau1_s = 1\ntau2_s = 2\n"
                       "theta_tau_deg = 3\n[rotation]\nrate_rad_per_s = 1\n"
                       "[[rotation.step]]\nrate_rad_per_s = 2\nt_s = 0.001\nrise_s = 1e-5\n"
                       "[[rotation.ramp]]\n[[rotation.sine]]\namplitude_rad_per_s = 50\nfreq_Hz = 100\n")


if __name__ == "__main__":
    main()
