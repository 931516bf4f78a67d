#!/usr/bin/env bash
# read-params.sh: read the identified parameters (IdentifiedParams frames, ID 0x210)
#
# Usage: read-params.sh [-a] [-n COUNT] [-T MS] [IFACE]
#   -a        every frame with all its fields (default: valid, verified, h, k_n,
#             alpha (rad and deg), h/k_n in %, Q,
#             printed only when they change)
#   -n COUNT  exit after COUNT IdentifiedParams frames (candump -n)
#   -T MS     exit after MS milliseconds without one (candump -T)
#   IFACE     SocketCAN interface (default vcan0)
#
# Runs candump -L filtered on the IdentifiedParams frame's ID and decodes each frame with
# decode_candump.py (frames with a bad CRC or length are printed as BAD).  Output lines:
#   (candump time) IdentifiedParams field=value ...
# GYRO_CONFIG=FILE.toml takes the ID and scalings from the file's [bus] table.
# Ctrl-C to stop.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == --help ]] && { usage; exit 0; }
watch_frames IdentifiedParams valid,verified,h_N_per_m,kn_N_per_m,alpha_rad,alpha_deg,h_rel_pct,Q "$@"
