#!/usr/bin/env bash
# watch-state.sh: watch the runner's state (Status frames, ID 0x200)
#
# Usage: watch-state.sh [-a] [-n COUNT] [-T MS] [IFACE]
#   -a        every frame with all its fields (default: state,fault_code,
#             printed only when they change)
#   -n COUNT  exit after COUNT Status frames (candump -n)
#   -T MS     exit after MS milliseconds without one (candump -T)
#   IFACE     SocketCAN interface (default vcan0)
#
# Runs candump -L filtered on the Status frame's ID and decodes each frame with
# decode_candump.py (frames with a bad CRC or length are printed as BAD).  Output lines:
#   (candump time) Status field=value ...
# GYRO_CONFIG=FILE.toml takes the ID and scalings from the file's [bus] table.
# Ctrl-C to stop.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == --help ]] && { usage; exit 0; }
watch_frames Status state,fault_code "$@"
