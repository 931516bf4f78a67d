#!/usr/bin/env bash
# fresh-debian-check.sh - verify the README's commands on a fresh Debian 12.
#
# Usage (as root):
#   tools/dev/fresh-debian-check.sh [options] [REPO [COMMAND...]]
#
#   REPO       git repository to test (default: the repo containing this
#              script). Only its *committed* HEAD is used: it is `git clone`d
#              into the chroot at /src, so uncommitted edits are NOT tested.
#   COMMAND    one or more shell command lines, run in order inside the same
#              chroot as `cd /src && bash -c "COMMAND"`. Default: the lines of
#              the first fenced code block (```) of REPO's README.md (blank
#              lines and lines starting with '#' are skipped).
#
# Options:
#   --rebuild-base  delete and re-debootstrap the cached base chroot
#   --keep          keep the scratch chroot afterwards (path is printed)
#   --log FILE      log file (default: /var/tmp/gyro-fresh-logs/<stamp>.log)
#   -h, --help      show this help
#
# Examples:
#   sudo tools/dev/fresh-debian-check.sh                 # README commands
#   sudo tools/dev/fresh-debian-check.sh /tmp/myclone 'bash tools/install-deps.sh'
#
# How it works:
#   1. Once, `debootstrap --variant=minbase bookworm` into
#      /var/tmp/gyro-fresh-base (cached; reused if present; built in
#      *.partial and renamed on success, so an aborted run is not cached).
#   2. Per run, the base is copied (cp -a) to a fresh scratch dir under
#      /var/tmp, so every run starts from an untouched minimal system.
#   3. The repo's HEAD is cloned to <scratch>/src; /proc, /dev, /sys are
#      bind-mounted, /etc/resolv.conf is copied in.
#   4. Each command runs in the chroot with a clean environment; the output
#      goes to the log and a PASS/FAIL/SKIP summary with timings is printed.
#      After the first failure the remaining commands are skipped.
#   5. On exit (including Ctrl-C / kill / errors) processes still running in
#      the chroot are stopped, everything is unmounted and the scratch dir is
#      deleted (unless --keep).
#
# Requirements: root, debootstrap, git, network access to the Debian mirror that this
# machine's apt sources name (read from /etc/apt/sources.list.d/*.sources or
# /etc/apt/sources.list; override with MIRROR=...).
# Exit status: 0 if all commands passed, 1 otherwise.
set -euo pipefail

BASE=/var/tmp/gyro-fresh-base
# The mirror: the first Debian archive URI in this machine's own apt sources.
apt_mirror() {
    local uri
    uri=$(sed -n 's/^URIs:[[:space:]]*\([^[:space:]]*\/debian\)\/\{0,1\}$/\1/p' /etc/apt/sources.list.d/*.sources 2>/dev/null | head -n1)
    [[ -n $uri ]] || uri=$(awk '$1 == "deb" && $2 !~ /^\[/ && $2 ~ /\/debian\/?$/ {print $2; exit}' /etc/apt/sources.list 2>/dev/null)
    [[ -n $uri ]] || { echo "fresh-debian-check: no Debian mirror in /etc/apt/sources*; set MIRROR=" >&2; exit 1; }
    echo "${uri%/}"
}
MIRROR=${MIRROR:-$(apt_mirror)}
SUITE=bookworm
LOGDIR=/var/tmp/gyro-fresh-logs

usage() { sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "$0"; }

script_dir=$(cd "$(dirname "$(readlink -f "${BASH_SOURCE[0]}")")" && pwd)
rebuild_base=0
keep=0
log=""
while [[ $# -gt 0 ]]; do
    case "$1" in
        --rebuild-base) rebuild_base=1; shift ;;
        --keep) keep=1; shift ;;
        --log) log=$2; shift 2 ;;
        -h|--help) usage; exit 0 ;;
        --) shift; break ;;
        -*) echo "unknown option: $1" >&2; usage >&2; exit 2 ;;
        *) break ;;
    esac
done

if [[ $# -gt 0 ]]; then
    repo=$1; shift
else
    repo=$(git -c safe.directory='*' -C "$script_dir" rev-parse --show-toplevel)
fi
repo=$(readlink -f "$repo")
commands=("$@")

if [[ $(id -u) -ne 0 ]]; then
    echo "fresh-debian-check: must run as root (debootstrap/chroot/mount)" >&2
    exit 2
fi
for tool in debootstrap git chroot mount umount; do
    command -v "$tool" >/dev/null || { echo "missing tool: $tool" >&2; exit 2; }
done

# git refuses repos owned by other users ("dubious ownership"); we only read.
GIT=(git -c safe.directory='*')
head_rev=$("${GIT[@]}" -C "$repo" rev-parse --verify HEAD) || {
    echo "fresh-debian-check: $repo has no committed HEAD" >&2; exit 2; }

if [[ ${#commands[@]} -eq 0 ]]; then
    readme=$("${GIT[@]}" -C "$repo" show HEAD:README.md 2>/dev/null) || {
        echo "fresh-debian-check: no README.md committed in $repo and no COMMAND given" >&2
        exit 2; }
    # Lines of the first ``` fenced block; skip blanks/comments, strip "$ ".
    mapfile -t commands < <(printf '%s\n' "$readme" | awk '
        /^[[:space:]]*```/ { if (inblock) exit; inblock = 1; next }
        inblock && $0 !~ /^[[:space:]]*(#|$)/ { sub(/^[[:space:]]*\$[[:space:]]+/, ""); print }')
    if [[ ${#commands[@]} -eq 0 ]]; then
        echo "fresh-debian-check: no commands found in README.md's first code block" >&2
        exit 2
    fi
fi

mkdir -p "$LOGDIR"
[[ -n "$log" ]] || log="$LOGDIR/$(date +%Y%m%d-%H%M%S).log"
mkdir -p "$(dirname "$log")"
: > "$log"
say() { printf '%s\n' "$*" | tee -a "$log"; }

say "fresh-debian-check: repo=$repo HEAD=$head_rev"
say "fresh-debian-check: log=$log"

# ---- 1. cached base chroot ------------------------------------------------
exec 9>"$BASE.lock"
flock 9   # serialise base creation between concurrent runs
if [[ $rebuild_base -eq 1 ]]; then
    rm -rf --one-file-system "$BASE"
fi
if [[ ! -x "$BASE/bin/bash" ]]; then
    say "fresh-debian-check: creating base $BASE (debootstrap $SUITE, minbase)..."
    rm -rf --one-file-system "$BASE.partial"
    t0=$(date +%s)
    if ! debootstrap --variant=minbase "$SUITE" "$BASE.partial" "$MIRROR" >>"$log" 2>&1; then
        say "fresh-debian-check: debootstrap FAILED (see $log)"
        exit 1
    fi
    mv "$BASE.partial" "$BASE"
    say "fresh-debian-check: base created in $(( $(date +%s) - t0 ))s"
else
    say "fresh-debian-check: reusing base $BASE"
fi

# ---- 2. scratch copy + cleanup trap ---------------------------------------
scratch=$(mktemp -d /var/tmp/gyro-fresh-run.XXXXXX)
root="$scratch/root"
mounted=()

# PIDs of processes whose root directory is our scratch chroot (only ours).
# shellcheck disable=SC2317  # called from cleanup (trap)
chroot_pids() {
    local p r
    for p in /proc/[0-9]*; do
        r=$(readlink "$p/root" 2>/dev/null) || continue
        [[ "$r" == "$root" ]] && echo "${p#/proc/}"
    done
}

# shellcheck disable=SC2317  # invoked via trap
kill_chroot_procs() {
    local pids n
    mapfile -t pids < <(chroot_pids)
    [[ ${#pids[@]} -gt 0 ]] || return 0
    echo "fresh-debian-check: stopping ${#pids[@]} process(es) in the chroot" >&2
    kill -TERM "${pids[@]}" 2>/dev/null
    for (( n=0; n<50; n++ )); do
        mapfile -t pids < <(chroot_pids)
        [[ ${#pids[@]} -gt 0 ]] || return 0
        sleep 0.1
    done
    kill -KILL "${pids[@]}" 2>/dev/null
    sleep 0.5
}

# shellcheck disable=SC2317  # invoked via trap
cleanup() {
    local rc=$? m i
    set +e
    kill_chroot_procs
    for (( i=${#mounted[@]}-1; i>=0; i-- )); do
        m=${mounted[i]}
        umount -R "$m" 2>/dev/null || umount -R -l "$m"
    done
    # Never rm -rf while anything is still mounted below the scratch dir.
    if grep -q " $scratch/" /proc/self/mountinfo; then
        echo "fresh-debian-check: mounts remain under $scratch; NOT deleting it" >&2
    elif [[ $keep -eq 1 ]]; then
        echo "fresh-debian-check: kept scratch chroot: $root" >&2
    else
        rm -rf --one-file-system "$scratch"
    fi
    flock -u 9 2>/dev/null
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

t0=$(date +%s)
cp -a "$BASE" "$root"
flock -u 9   # base copied; other runs may proceed
say "fresh-debian-check: scratch chroot $root ($(( $(date +%s) - t0 ))s to copy)"

# ---- 3. repo, mounts, resolv.conf -----------------------------------------
"${GIT[@]}" clone --quiet --no-hardlinks "$repo" "$root/src" >>"$log" 2>&1
"${GIT[@]}" -C "$root/src" checkout --quiet --detach "$head_rev" >>"$log" 2>&1

mount --bind /proc "$root/proc";  mounted+=("$root/proc")
mount --rbind /dev "$root/dev";   mounted+=("$root/dev")
mount --make-rslave "$root/dev"
mount --rbind /sys "$root/sys";   mounted+=("$root/sys")
mount --make-rslave "$root/sys"
rm -f "$root/etc/resolv.conf"
cp -L /etc/resolv.conf "$root/etc/resolv.conf"

# ---- 4. run the commands --------------------------------------------------
results=()
failed=0
for cmd in "${commands[@]}"; do
    if [[ $failed -ne 0 ]]; then
        results+=("SKIP     -    $cmd")
        continue
    fi
    say ""
    say "===== RUN: $cmd"
    t0=$(date +%s)
    set +e
    # shellcheck disable=SC2016  # $1 expands inside the chroot's bash
    chroot "$root" /usr/bin/env -i \
        HOME=/root USER=root LOGNAME=root LANG=C.UTF-8 TERM=dumb \
        PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
        /bin/bash -c 'cd /src && bash -c "$1"' fresh-check "$cmd" \
        </dev/null >>"$log" 2>&1 &
    # Run in the background and `wait`, so INT/TERM traps fire immediately
    # (cleanup then stops everything running inside the chroot).
    wait $!
    rc=$?
    set -e
    dt=$(( $(date +%s) - t0 ))
    if [[ $rc -eq 0 ]]; then
        results+=("$(printf 'PASS %6ss  %s' "$dt" "$cmd")")
    else
        results+=("$(printf 'FAIL %6ss  %s  (exit %d)' "$dt" "$cmd" "$rc")")
        failed=1
    fi
    say "===== $( [[ $rc -eq 0 ]] && echo PASS || echo "FAIL (exit $rc)" ) in ${dt}s: $cmd"
done

say ""
say "===== SUMMARY (fresh Debian $SUITE, HEAD ${head_rev:0:12})"
for r in "${results[@]}"; do say "$r"; done
say "log: $log"
exit "$failed"
