#!/usr/bin/env bash
# set-loop-gain.sh: set the front end's energy or quadrature loop (an FeCommand, 0x060)
#
# Usage: set-loop-gain.sh IFACE energy KP KI A_REF
#        set-loop-gain.sh IFACE quad KP KI
#   IFACE   SocketCAN interface
#   energy  SetEnergyLoop: the amplitude loop on a_ref - sqrt(E); KP in V/m, KI in
#           V/(m s), A_REF the amplitude in m (0 turns the loop off)
#   quad    SetQuadLoop (on): the loop on Q/E; KP in V/m, KI in V/(m s)
#
# Sends one FeCommand frame (CAN FD, CRC-16 included; built by frame.py) with cansend and
# prints the cansend command line on stderr.  The front end resets the loop's integrator
# on it, and refuses it (status bit 0x0080) for arguments that are not finite.  The
# sequence number counts up per interface, apart from the Commands' (state in
# ${XDG_RUNTIME_DIR:-/tmp}/gyro-hil-cmd-seq.fe.IFACE; SEQ=N overrides).
# GYRO_CONFIG=FILE.toml takes the frame ID from the file's [bus] table.  Watch the
# effect with watch-frontend.sh.  Exit status: cansend's, 2 on bad arguments.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == -h || ${1:-} == --help ]] && { usage; exit 0; }
[[ $# -ge 4 ]] || { usage; exit 2; }
iface=$1 loop=$2 kp=$3 ki=$4
number='^[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$'
for v in "$kp" "$ki" "${@:5}"; do
    [[ $v =~ $number ]] || die "'$v' is not a number"
done
case $loop in
    energy)
        [[ $# -eq 5 ]] || { usage; exit 2; }
        send_fe_command "$iface" set-energy-loop --args "$5" "$kp" "$ki" ;;
    quad)
        [[ $# -eq 4 ]] || { usage; exit 2; }
        send_fe_command "$iface" set-quad-loop --arg-u8 1 --args 0 "$kp" "$ki" ;;
    *) usage; exit 2 ;;
esac
