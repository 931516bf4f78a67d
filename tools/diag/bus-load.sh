#!/usr/bin/env bash
# bus-load.sh: the bus load of a candump -L log, overall and per window (busload.py)
#
# Usage: bus-load.sh LOGFILE|- [busload.py options]
#   e.g. bus-load.sh run.log                          at 1 / 5 Mbit/s, 100 ms windows
#        bus-load.sh run.log --nominal-bps 500e3 --data-bps 2e6 --window-ms 10
#        bus-load.sh run.log --from 1.0 --to 2.0 --json load.json
#        bus-load.sh run.log --max-load 0.5          exit 1 above 50 %
#
# Counts every frame's bits after the Linux kernel's can/length.h with worst-case bit
# stuffing (--no-stuffing: none), the arbitration and the frame's end at the nominal
# rate, the data phase of FD frames with BRS at the data rate (docs/frontend.md §7).
# Record the log with record.sh.  Exit status: 0; 1 --max-load exceeded; 2 bad
# arguments, an unreadable file or a malformed log.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
[[ $# -ge 1 && $1 != -h && $1 != --help ]] || { usage; exit 2; }
exec "$PYTHON" "$DIAG_DIR/busload.py" "$@"
