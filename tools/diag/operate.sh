#!/usr/bin/env bash
# operate.sh: switch the runner to OPERATE (dual-stage control; needs a finished trim)
#
# Usage: operate.sh [IFACE]
#   IFACE   SocketCAN interface (default vcan0)
#
# Sends one Command frame (ID 0x050, CAN FD, CRC-16 included; built by frame.py) with
# cansend, and prints the cansend command line on stderr.  The sequence number counts
# up per interface (state in ${XDG_RUNTIME_DIR:-/tmp}/gyro-hil-cmd-seq.IFACE; SEQ=N
# overrides).  GYRO_CONFIG=FILE.toml takes the frame ID from the file's [bus] table.
# Watch the effect with watch-state.sh.  Exit status: cansend's, 2 on bad arguments.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == -h || ${1:-} == --help ]] && { usage; exit 0; }
send_command "${1:-vcan0}" operate
