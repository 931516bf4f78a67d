#!/usr/bin/env python3
"""Independent encoder of one project Command frame, in cansend syntax.

Written from the layout in drivers/include/gyro/bus/codec.hpp, not from the C++ code:
  Command  id 0x050, CAN FD with BRS, 20 bytes:
    0:u8 seq 1:u8 code 2:u8 arg_u8 3:u8 rsv 4:f32 arg0 8:f32 arg1 12:f32 arg2
    16:u16 rsv 18:u16 crc   (little-endian; CRC-16/CCITT-FALSE over bytes 0..17)
Usage: mkframe.py SEQ CODE ARG_U8 ARG0 ARG1 ARG2   ->  prints e.g. 050##1<40 hex digits>
"""
import struct
import sys


def crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


assert crc16_ccitt_false(b"123456789") == 0x29B1


def command(seq: int, code: int, arg_u8: int, a0: float, a1: float, a2: float) -> str:
    body = struct.pack("<BBBBfffH", seq, code, arg_u8, 0, a0, a1, a2, 0)
    payload = body + struct.pack("<H", crc16_ccitt_false(body))
    assert len(payload) == 20
    return "050##1" + payload.hex().upper()  # flags nibble 1 = BRS


if __name__ == "__main__":
    if len(sys.argv) != 7:
        sys.exit(__doc__)
    s, c, u = (int(x, 0) for x in sys.argv[1:4])
    print(command(s, c, u, *(float(x) for x in sys.argv[4:7])))
