#!/usr/bin/env bash
# watch-frontend.sh: watch the front end's averaged variables (FeTelemetry, ID 0x130)
#
# Usage: watch-frontend.sh [-a] [-n COUNT] [-T MS] [IFACE]
#   -a        every field (status bits, Cx_m..Sy_m, u_E_V, u_Q_V_per_m, R, S, L ...)
#             (default: mode, capture, E, Q, theta_deg, omega_rad_s)
#   -n COUNT  exit after COUNT FeTelemetry frames (candump -n)
#   -T MS     exit after MS milliseconds without one (candump -T)
#   IFACE     SocketCAN interface (default vcan0)
#
# Runs candump -L filtered on the FeTelemetry frame's ID and decodes each frame with
# decode_candump.py: E = Cx^2+Sx^2+Cy^2+Sy^2 (m^2), Q = 2(Cx Sy - Cy Sx) (m^2, > 0:
# counter-clockwise), theta = atan2(S, R)/2 the pattern angle mod 180 deg, omega the
# PLL's frequency (docs/frontend.md §3).  One line per tick (2 kHz by default): use -n.
#   (candump time) FeTelemetry mode=Run capture=Idle E=... Q=... theta_deg=... ...
# GYRO_CONFIG=FILE.toml takes the ID from the file's [bus] table.  Ctrl-C to stop.
# Exit status: candump's; 2 on bad arguments.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == -h || ${1:-} == --help ]] && { usage; exit 0; }
watch_frames FeTelemetry mode,capture,E,Q,theta_deg,omega_rad_s "$@"
