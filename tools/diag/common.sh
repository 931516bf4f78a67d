# shellcheck shell=bash
# Shared by the tools/diag scripts (sourced, not run).  Environment:
#   GYRO_CONFIG=FILE.toml  take frame IDs and scalings from the file's [bus] table
#                          (a real front-end board); default the built-in defaults
#   PYTHON=...             the interpreter with python3-can (default /usr/bin/python3)
#   SEQ=N                  command sequence number to use (default: a per-interface
#                          counter in $GYRO_DIAG_STATE, default ${XDG_RUNTIME_DIR:-/tmp})
DIAG_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
PYTHON=${PYTHON:-/usr/bin/python3}
[[ -x $PYTHON ]] || PYTHON=python3
CONFIG_ARGS=()
[[ -n ${GYRO_CONFIG:-} ]] && CONFIG_ARGS=(--config "$GYRO_CONFIG")

die() { echo "${0##*/}: error: $*" >&2; exit 2; }

need() {
    command -v "$1" >/dev/null 2>&1 || die "$1 not found (apt-get install ${2:-can-utils})"
}

check_iface() {
    # Only a warning: the interface may be on another host's namespace in odd setups.
    [[ -e /sys/class/net/$1 ]] ||
        echo "${0##*/}: warning: no network interface $1 (ip link add dev $1 type vcan)" >&2
}

# seq_file KEY: where the last sequence number sent for KEY (an interface) is kept.
seq_file() { echo "${GYRO_DIAG_STATE:-${XDG_RUNTIME_DIR:-/tmp}}/gyro-hil-cmd-seq.$1"; }

next_seq() {
    if [[ -n ${SEQ:-} ]]; then echo "$SEQ"; return; fi
    local n=0 f last=""
    f=$(seq_file "$1")
    [[ -r $f ]] && last=$(<"$f")
    [[ $last =~ ^[0-9]+$ ]] && n=$(( (10#$last + 1) % 256 ))
    echo "$n" >"$f" 2>/dev/null || true
    echo "$n"
}

# send_command IFACE COMMAND [frame.py args...]
send_command() {
    local iface=$1 cmd=$2; shift 2
    need cansend
    check_iface "$iface"
    local frame
    frame=$("$PYTHON" "$DIAG_DIR/frame.py" "$cmd" --seq "$(next_seq "$iface")" \
        "${CONFIG_ARGS[@]}" "$@") || exit 2
    echo "cansend $iface $frame" >&2
    cansend "$iface" "$frame"
}

# send_fe_command IFACE COMMAND [frame.py args...]: an FeCommand (front-end mode,
# docs/frontend.md §4); its sequence numbers count apart from the Commands'.
send_fe_command() {
    local iface=$1 cmd=$2; shift 2
    need cansend
    check_iface "$iface"
    local frame
    frame=$("$PYTHON" "$DIAG_DIR/frame.py" "$cmd" --seq "$(next_seq "fe.$iface")" \
        "${CONFIG_ARGS[@]}" "$@") || exit 2
    echo "cansend $iface $frame" >&2
    cansend "$iface" "$frame"
}

# watch_frames NAME "FIELDS" ARGS... : candump filtered on one frame type, decoded.
#   Options in ARGS: -n COUNT (exit after COUNT frames), -T MS (exit after MS ms
#   without a frame), -a (every frame, all fields; default: FIELDS, on change only),
#   then IFACE (default vcan0).
watch_frames() {
    local name=$1 fields=$2; shift 2
    local count=() timeout=() all=0 opt OPTIND=1
    while getopts "n:T:ah" opt; do
        case $opt in
            n) count=(-n "$OPTARG") ;;
            T) timeout=(-T "$OPTARG") ;;
            a) all=1 ;;
            *) usage; exit 2 ;;
        esac
    done
    shift $((OPTIND - 1))
    (( $# <= 1 )) || { usage; exit 2; }
    local iface=${1:-vcan0}
    need candump
    check_iface "$iface"
    local filter
    filter=$("$PYTHON" "$DIAG_DIR/frame.py" --filter "$name" "${CONFIG_ARGS[@]}") || exit 2
    local show=(--fields "$fields" --changes)
    (( all )) && show=()
    local buf=()
    command -v stdbuf >/dev/null 2>&1 && buf=(stdbuf -oL)
    "${buf[@]}" candump -L "${count[@]}" "${timeout[@]}" "$iface,$filter" |
        "$PYTHON" "$DIAG_DIR/decode_candump.py" - --only "$name" --no-summary \
            --abs-time "${show[@]}" "${CONFIG_ARGS[@]}"
}

# usage: prints the calling script's header comment.
usage() { sed -n '2,/^[^#]/{/^#/s/^# \{0,1\}//p}' "$0"; }
