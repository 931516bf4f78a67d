#!/usr/bin/env bash
# capture.sh: run one front-end capture and write the record as CSV (capture.py)
#
# Usage: capture.sh [-v VOLTS] [-a AXIS_RAD] [-r RECORD_S] [-t TIMEOUT_S] IFACE ID OUT.csv
#   -v VOLTS     deflection voltage (default 1)      -a AXIS_RAD  its axis (default 0)
#   -r RECORD_S  seconds recorded after the release (default 0.05)
#   -t TIMEOUT_S seconds to wait for the first block (default 30)
#   IFACE        SocketCAN interface with CAN FD and the kernel's CAN_ISOTP
#   ID           record id 1..255
#   OUT.csv      written: '# key=value' header lines, then t_s,x_m,y_m
#
# Starts `isotprecv -s 701 -d 700 -l -L 72:64:1 -m F6 IFACE` (can-utils; the IDs from
# [bus] isotp_fc_id / isotp_data_id), sends StartCapture (an FeCommand, built by
# capture.py and sent with cansend), checks every block's tag, record id, index and
# CRC-32 (docs/frontend.md §6), asks again for missing blocks with RequestBlocks (3
# rounds, 1 s apart) and writes the record.  The FeCommand sequence number continues
# set-loop-gain.sh's (SEQ=N overrides).  GYRO_CONFIG=FILE.toml takes the IDs from the
# file's [bus] table.  Exit status: 0 written; 1 the record is incomplete; 2 bad
# arguments or a missing tool.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ ${1:-} == --help ]] && { usage; exit 0; }
opts=()
while getopts "v:a:r:t:h" opt; do
    case $opt in
        v) opts+=(--volts "$OPTARG") ;;
        a) opts+=(--axis-rad "$OPTARG") ;;
        r) opts+=(--record-s "$OPTARG") ;;
        t) opts+=(--timeout "$OPTARG") ;;
        h) usage; exit 0 ;;
        *) usage; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
[[ $# -eq 3 ]] || { usage; exit 2; }
iface=$1 id=$2 out=$3
if ! [[ $id =~ ^[0-9]+$ ]] || (( 10#$id < 1 || 10#$id > 255 )); then
    die "ID must be 1..255, not '$id'"
fi
need cansend
need isotprecv
check_iface "$iface"
if [[ -n ${SEQ:-} ]]; then opts+=(--seq "$SEQ"); else opts+=(--seq-state "$(seq_file "fe.$iface")"); fi
exec "$PYTHON" "$DIAG_DIR/capture.py" "$iface" "$((10#$id))" "$out" "${opts[@]}" "${CONFIG_ARGS[@]}"
