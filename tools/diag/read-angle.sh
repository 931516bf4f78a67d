#!/usr/bin/env bash
# read-angle.sh: read the precession angle output (AngleOutput frames, ID 0x220)
#
# Usage: read-angle.sh [-a] [-n COUNT] [-T MS] [IFACE]
#   -a        every frame with all its fields (default: valid, device_time_ns,
#             phi_deg, ideal_deg, a_m, b_m,
#             printed only when they change)
#   -n COUNT  exit after COUNT AngleOutput frames (candump -n)
#   -T MS     exit after MS milliseconds without one (candump -T)
#   IFACE     SocketCAN interface (default vcan0)
#
# Runs candump -L filtered on the AngleOutput frame's ID and decodes each frame with
# decode_candump.py (frames with a bad CRC or length are printed as BAD).  Output lines:
#   (candump time) AngleOutput field=value ...
# GYRO_CONFIG=FILE.toml takes the ID and scalings from the file's [bus] table.
# Ctrl-C to stop.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == --help ]] && { usage; exit 0; }
watch_frames AngleOutput valid,device_time_ns,phi_deg,ideal_deg,a_m,b_m "$@"
