#!/usr/bin/python3
"""Prints a gyro-hil Command or FeCommand frame in cansend's format, CRC included.

Usage:
  frame.py COMMAND [--seq N] [--arg-u8 N] [--args A0 [A1 [A2]]] [--id HEX]
           [--extended] [--no-brs] [--config FILE.toml] [--fe]
  frame.py --decode ID#HEX | ID##FHEX     (decode one frame, e.g. from candump)
  frame.py --filter NAME    (candump filter for frame type NAME, e.g. 200:7FF)

COMMAND is a code name (start-calibration, operate, rearm, stop, set-rotation-profile,
add-perturbation, inject-fault; case and - or _ do not matter) or a number 1..7.
Arguments by command (see tools/gyro-hil.dbc, CM_ BO_ 80):
  start-calibration     --arg-u8 method (0 auto, 1 deflect-and-release, 2 energy drive)
  set-rotation-profile  --arg-u8 kind (0 constant, 1 sine) --args rate|offset amp freq
  add-perturbation      --args delta_h_rel delta_alpha_rad
  inject-fault          --arg-u8 kind (0 clear 1 drop 2 delay 3 corrupt 4 silence)
                        --args probability|count duration_s delay_s
Front-end mode's FeCommand frames (ID 0x060, docs/frontend.md §4; a number 1..7 with
--fe): set-mode, set-energy-loop, set-quad-loop, set-pll, set-capture-timing,
start-capture, request-blocks, e.g.
  set-energy-loop       --args a_ref_m kp_V_per_m ki_V_per_m_s
  set-quad-loop         --arg-u8 1|0 --args 0 kp_V_per_m ki_V_per_m_s
  start-capture         --arg-u8 record_id --args deflection_V axis_rad record_s
The ID and the 11/29-bit width come from --id/--extended or the [bus] table of --config
(default 0x050, 11 bit).  Example:
  cansend vcan0 "$(frame.py start-calibration --seq 1)"
Exit status 2 on bad arguments.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import gyroframes as gf  # noqa: E402


def main(argv=None) -> int:
    argv = gf.protect_negative_numbers(sys.argv[1:] if argv is None else list(argv))
    p = argparse.ArgumentParser(prog="frame.py", description=__doc__.split("\n")[0])
    p.add_argument("command", nargs="?", help="command name or code 1..7")
    p.add_argument("--seq", type=int, default=0, help="sequence counter 0..255")
    p.add_argument("--arg-u8", type=int, default=0)
    p.add_argument("--args", type=float, nargs="+", default=[], metavar="A")
    p.add_argument("--id", type=lambda s: int(s, 16), default=None, help="CAN ID, hex")
    p.add_argument("--extended", action="store_true", help="29-bit identifier")
    p.add_argument("--no-brs", action="store_true", help="no bit rate switch flag")
    p.add_argument("--config", help="gyro-hil TOML file with a [bus] table")
    p.add_argument("--decode", metavar="FRAME", help="decode one ID#HEX frame instead")
    p.add_argument("--filter", metavar="NAME", help="print the candump filter of a frame")
    p.add_argument("--fe", action="store_true",
                   help="a numeric COMMAND is an FeCommand code (names tell by themselves)")
    a = p.parse_args(argv)
    try:
        cfg = gf.BusConfig.from_toml(a.config) if a.config else gf.BusConfig()
        if a.filter:
            isotp = {v: k for k, v in cfg.isotp_ids().items()}
            if a.filter not in gf.LENGTHS and a.filter not in isotp:
                raise ValueError(f"--filter takes one of {', '.join(gf.LENGTHS)}, "
                                 + ", ".join(isotp))
            can_id = isotp.get(a.filter) or cfg.id_of(a.filter)
            print(f"{can_id:08X}:1FFFFFFF" if cfg.extended_ids else f"{can_id:03X}:7FF")
            return 0
        if a.decode:
            ident, _, rest = a.decode.partition("#")
            if rest.startswith("#"):
                rest = rest[2:]
            data = bytes.fromhex(rest.replace(".", ""))
            name = cfg.ids().get(int(ident, 16))
            if name is None:
                raise ValueError(f"ID {ident} is none of ours")
            fields = gf.decode(name, data, cfg)
            print(name, " ".join(f"{k}={v}" for k, v in fields.items()))
            return 0
        if a.command is None:
            p.error("a command is needed")
        if len(a.args) > 3:
            p.error("at most three --args")
        code = int(a.command) if a.command.isdigit() else a.command
        fe = a.fe if isinstance(code, int) else \
            gf.command_code(code, gf.FE_COMMAND_CODES) is not None
        encode = gf.encode_fe_command if fe else gf.encode_command
        data = encode(code, seq=a.seq, arg_u8=a.arg_u8, args=tuple(a.args))
        can_id = a.id if a.id is not None else (cfg.fe_command_id if fe else cfg.command_id)
        extended = a.extended or cfg.extended_ids
        if can_id > (0x1FFFFFFF if extended else 0x7FF):
            raise ValueError(f"ID 0x{can_id:X} does not fit {29 if extended else 11} bits")
        print(gf.cansend_text(can_id, data, extended=extended,
                              brs=cfg.brs and not a.no_brs))
        return 0
    except (ValueError, OSError, gf.DecodeError) as e:
        print(f"frame.py: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
