#!/usr/bin/env bash
# The vcan tier's checks, run one after the other where vcan0 exists (natively or in the
# QEMU VM: tools/vcan/run-in-vm.sh OUTDIR -- tests/vcan/vcan-tier.sh CHECK...).
# Each CHECK is "NAME::SHELL COMMAND".  Prints one PASS/FAIL line per check with its
# time, and exits 1 if any failed.  Logs go to $GYRO_VCAN_OUTDIR (or /tmp).
set -uo pipefail
out=${GYRO_VCAN_OUTDIR:-/tmp}
failed=()
t0=$(date +%s.%N)
since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN{printf "%.2f", b-a}'; }
echo "vcan-tier: kernel $(uname -r), $(ip -br link show type vcan 2>/dev/null | tr -s ' ' | paste -sd';')"
for check in "$@"; do
  name=${check%%::*}
  cmd=${check#*::}
  echo "=== $name: $cmd"
  t=$(date +%s.%N)
  bash -c "$cmd" 2>&1
  rc=$?
  if [[ $rc -eq 0 ]]; then
    echo "=== $name: PASS ($(since "$t") s)"
  else
    echo "=== $name: FAIL, exit $rc ($(since "$t") s)"
    failed+=("$name")
  fi
done
echo "vcan-tier: $(( $# - ${#failed[@]} ))/$# checks passed in $(since "$t0") s${failed:+; failed: ${failed[*]}}"
[[ ${#failed[@]} -eq 0 ]]
