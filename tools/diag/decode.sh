#!/usr/bin/env bash
# decode.sh: decode a candump -L log of the gyro-hil bus (one line per frame + summary)
#
# Usage: decode.sh FILE|- [decode_candump.py options]
#   e.g. decode.sh run.log --no-frames          summary only
#        decode.sh run.log --only Status,IdentifiedParams
#        decode.sh run.log --strict --json summary.json
#
# Calls decode_candump.py (python3-can's log reader + a decoder written from the frame
# layout in codec.hpp): per frame its time, name and fields; then counts per frame type,
# CRC failures and other bad frames, error frames, unknown IDs and sequence gaps per
# sender.  GYRO_CONFIG=FILE.toml takes IDs and scalings from the file's [bus] table.
# Exit status: 0 decoded, 1 --strict found bad/lost frames, 2 unreadable or malformed log.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ $# -ge 1 && $1 != -h && $1 != --help ]] || { usage; exit 2; }
exec "$PYTHON" "$DIAG_DIR/decode_candump.py" "$@" "${CONFIG_ARGS[@]}"
