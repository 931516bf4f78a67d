# Shared by the vcan tier's live checks (fault-vcan.sh, diag-live.sh), sourced after
# setting: vcan_name (the log prefix), out (the log directory), src, iface, and
# fail_logs (files in $out whose tails a failure prints).  Starts the clock, keeps the
# background pids for the cleanup trap, and gives the polling helpers.
vcan_t0=$(date +%s.%N)
since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}'; }
say() { echo "$vcan_name: [$(since "$vcan_t0") s] $*"; }
pids=()
# The process has ended (gone, or a zombie not yet waited for: kill -0 still succeeds then).
gone() {
  local st
  st=$(cut -d' ' -f3 "/proc/$1/stat" 2>/dev/null) || return 0
  [[ -z $st || $st == Z ]]
}
cleanup() {
  for p in "${pids[@]}"; do gone "$p" || kill -TERM "$p" 2>/dev/null; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null; done
}
trap cleanup EXIT
fail() {
  echo "$vcan_name: FAIL: $*"
  local f
  for f in "${fail_logs[@]}"; do
    [[ -s $out/$f ]] && { echo "--- $f (tail)"; tail -n 8 "$out/$f"; }
  done
  exit 1
}
# wait_for SECONDS COMMAND...: polls COMMAND every 0.1 s until it succeeds.
wait_for() {
  local deadline=$(( $(date +%s) + $1 )); shift
  until "$@"; do
    (( $(date +%s) < deadline )) || return 1
    sleep 0.1
  done
}
# candump's socket is bound (its fd table holds a socket): what it sends from now on is seen.
bound() { ls -l "/proc/$1/fd" 2>/dev/null | grep -q 'socket:'; }
# socketcan_config OUT: the demo's configuration on SocketCAN $iface.
socketcan_config() {
  sed -E -e 's/^transport *=.*/transport = "socketcan"/' -e "s/^interface *=.*/interface = \"$iface\"/" \
    "$src/config/gyro-hil.toml" > "$1"
  grep -q '^transport = "socketcan"' "$1" || fail "could not write $1"
}
