#!/usr/bin/env bash
# record.sh: record the bus to a candump -L log file (what decode.sh and canplayer read)
#
# Usage: record.sh [-n COUNT] [-T MS] FILE [IFACE]
#   FILE      log file to write (overwritten); "-" for standard output
#   -n COUNT  stop after COUNT frames        -T MS  stop after MS ms of silence
#   IFACE     SocketCAN interface (default vcan0)
#
# Runs candump -L on every frame of IFACE, error frames included (filter 0:0 and error
# mask FFFFFFFF, so that bus errors show in the log), until Ctrl-C, COUNT or the
# timeout.  The log has one line per frame: (seconds.microseconds) IFACE ID##FHEX.
# A note with the interface's receive-drop counter (ip -s link: rx dropped) before and
# after goes to stderr, since candump itself cannot see frames the kernel dropped.
set -euo pipefail
# shellcheck source-path=SCRIPTDIR source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"
count=() timeout=()
while getopts "n:T:h" opt; do
    case $opt in
        n) count=(-n "$OPTARG") ;;
        T) timeout=(-T "$OPTARG") ;;
        *) usage; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
[[ $# -ge 1 ]] || { usage; exit 2; }
file=$1 iface=${2:-vcan0}
need candump
check_iface "$iface"
rx_dropped() { cat "/sys/class/net/$iface/statistics/rx_dropped" 2>/dev/null || echo "?"; }
before=$(rx_dropped)
status=0
if [[ $file == - ]]; then
    candump -L "${count[@]}" "${timeout[@]}" "$iface,0:0,#FFFFFFFF" || status=$?
else
    echo "record.sh: recording $iface to $file (Ctrl-C to stop)" >&2
    trap ':' INT  # let candump take the Ctrl-C, then report
    candump -L "${count[@]}" "${timeout[@]}" "$iface,0:0,#FFFFFFFF" >"$file" || status=$?
    echo "record.sh: $(wc -l <"$file") frames in $file" >&2
fi
echo "record.sh: $iface rx_dropped before $before, after $(rx_dropped)" >&2
# candump exits 0 on Ctrl-C (its SIGINT handler ends the loop); 130 if killed by it.
(( status == 0 || status == 130 )) || exit "$status"
exit 0
