#!/usr/bin/env bash
# Runs COMMAND where SocketCAN vcan interfaces exist: natively when this kernel can make
# them, else inside a QEMU VM booted from Debian's own kernel package (docs/design.md §7).
#
#   tools/vcan/run-in-vm.sh OUTDIR -- COMMAND [ARG...]
#
# Prints COMMAND's output (stdout and stderr) and exits with COMMAND's exit code.  Exits
# 125 (and says why, with the VM console's tail) when the VM cannot boot, the host share
# or the vcan setup fails, or the VM does not finish within GYRO_VCAN_TIMEOUT seconds;
# with REQUIRE_VCAN=0 (default 1) those exit 77 instead, CTest's skip code.
#
# In the VM the host's root file system is mounted read-only and COMMAND runs chrooted
# into it, in the current directory, so the build tree, candump/cansend and python3 are
# the host's own.  Writable inside: OUTDIR (the host folder itself, shared over 9p),
# /tmp, /var/tmp, /run and /dev/shm (tmpfs, lost at the end; the repository, the working
# folder and GYRO_VCAN_KEEP stay visible, read-only, when they lie under one of them).  Environment passed in:
# every GYRO_*, GTEST_*, REQUIRE_VCAN* and PYTHON* variable; PATH is Debian's default
# (GYRO_VCAN_PATH to change it: shims such as pyenv's are slow under emulation).
# GYRO_IN_VM=1 is set inside.  No network in the VM.
#
# Environment:
#   GYRO_VCAN_MODE     auto (default) | native | vm
#   GYRO_VCAN_IFACES   interfaces to create, "NAME[:MTU] ..." (default "vcan0"; MTU 72 = CAN FD,
#                      16 = classic only)
#   GYRO_VCAN_CACHE    kernel cache (default /var/tmp/gyro-vcan); the kernel package is
#                      downloaded once with apt-get download and unpacked with dpkg -x,
#                      never installed
#   GYRO_VCAN_TIMEOUT  seconds for the whole VM run (default 300)
#   GYRO_VCAN_MEM      VM memory in MiB (default 1024)
# Files left in OUTDIR/.gyro-vm/: run.sh (what ran), output.log, rc, console.log.
set -euo pipefail

prog=run-in-vm
# 125: vcan could not be had (no VM, no boot, timeout); 77 instead with REQUIRE_VCAN=0,
# which CTest reports as skipped.  Never 77 otherwise: in CI this tier must run.
die() {
  echo "$prog: error: $*" >&2
  [[ ${REQUIRE_VCAN:-1} == 0 ]] && { echo "$prog: REQUIRE_VCAN=0: reporting a skip" >&2; exit 77; }
  exit 125
}
note() { echo "$prog: $*" >&2; }

[[ $# -ge 3 && $2 == "--" ]] || { sed -n '2,30p' "$0" >&2; die "usage: $0 OUTDIR -- COMMAND [ARG...]"; }
outdir=$1
repo_root=$(cd "$(dirname "$(readlink -f "$0")")/../.." && pwd -P)
shift 2
mkdir -p "$outdir" || die "cannot create $outdir"
outdir=$(cd "$outdir" && pwd -P)
state="$outdir/.gyro-vm"
rm -rf "$state"
mkdir -p "$state"

mode=${GYRO_VCAN_MODE:-auto}
ifaces=${GYRO_VCAN_IFACES:-vcan0}
cache=${GYRO_VCAN_CACHE:-/var/tmp/gyro-vcan}
vm_timeout=${GYRO_VCAN_TIMEOUT:-300}
mem=${GYRO_VCAN_MEM:-1024}
t_start=$(date +%s.%N)

# --- the command, as a script both ways run ------------------------------------------
{
  echo '#!/bin/bash'
  printf 'export PATH=%q\n' "${GYRO_VCAN_PATH:-/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin}"
  echo 'export HOME=/tmp LANG=C.UTF-8'
  while IFS= read -r name; do
    [[ $name =~ ^(GYRO_|GTEST_|REQUIRE_VCAN|PYTHON) ]] || continue
    printf 'export %s=%q\n' "$name" "${!name}"
  done < <(compgen -e)
  printf 'export GYRO_VCAN_OUTDIR=%q\n' "$outdir"
  printf 'cd %q || exit 126\n' "$PWD"
  printf 'exec'
  printf ' %q' "$@"
  echo
} > "$state/run.sh"

# Creates (if needed) and brings up each "NAME[:MTU]" with the given ip(8).
setup_ifaces() {  # ip_binary
  local ipb=$1 spec name mtu
  for spec in $ifaces; do
    name=${spec%%:*}
    mtu=${spec#*:}
    [[ $mtu == "$spec" ]] && mtu=72
    "$ipb" link show dev "$name" >/dev/null 2>&1 || "$ipb" link add dev "$name" type vcan || return 1
    "$ipb" link set dev "$name" mtu "$mtu" || return 1
    "$ipb" link set dev "$name" up || return 1
  done
}

# --- native, when this kernel has vcan ------------------------------------------------
can_native() {
  command -v ip >/dev/null || return 1
  local first=${ifaces%% *}
  first=${first%%:*}
  ip link show dev "$first" 2>/dev/null | grep -q 'link/can' && return 0
  if ip link add dev "$first" type vcan 2>/dev/null; then return 0; fi
  return 1
}

if [[ $mode == native || $mode == auto ]] && can_native; then
  note "native vcan (kernel $(uname -r))"
  setup_ifaces "$(command -v ip)" || die "cannot set up $ifaces natively"
  set +e
  bash "$state/run.sh" > "$state/output.log" 2>&1
  rc=$?
  set -e
  echo "$rc" > "$state/rc"
  cat "$state/output.log"
  note "native run: exit $rc, $(awk -v a="$t_start" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}') s"
  exit "$rc"
fi
[[ $mode == native ]] && die "GYRO_VCAN_MODE=native but this kernel cannot create vcan (ip link add dev ... type vcan failed)"
if [[ -n ${GYRO_IN_VM:-} ]]; then die "already inside the VM and vcan is not there"; fi

# --- VM: tools ------------------------------------------------------------------------
need_pkgs=()
command -v qemu-system-x86_64 >/dev/null || need_pkgs+=(qemu-system-x86)
[[ $(dpkg-query -W -f='${Status}' busybox-static 2>/dev/null) == "install ok installed" ]] || need_pkgs+=(busybox-static)
command -v cpio >/dev/null || need_pkgs+=(cpio)
command -v candump >/dev/null || need_pkgs+=(can-utils)
if [[ ${#need_pkgs[@]} -gt 0 ]]; then
  if [[ $(id -u) -eq 0 ]]; then
    note "installing ${need_pkgs[*]}"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
        --no-install-recommends "${need_pkgs[@]}"; } >&2 || die "apt-get install ${need_pkgs[*]} failed"
  else
    die "missing ${need_pkgs[*]}: run tools/install-deps.sh as root"
  fi
fi
[[ -x /bin/busybox ]] && /bin/busybox ls >/dev/null 2>&1 || die "/bin/busybox (busybox-static) not usable"

# --- VM: the kernel, downloaded once into the cache -----------------------------------
modules=(virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci netfs
         fscache 9pnet 9pnet_virtio 9p can can-raw can-dev vcan)
# Loaded when the kernel package has them (the ISO-TP checks need can-isotp, the
# kernel's CAN_ISOTP sockets); a missing one is noted, not fatal.
optional_modules=(can-isotp)
mkdir -p "$cache" || die "cannot create the cache $cache"
exec 9> "$cache/.lock"
flock 9
kernel_pkg() {
  apt-cache depends linux-image-amd64 2>/dev/null |
    sed -n 's/^ *Depends: \(linux-image-6\.1\.[^ ]*-amd64\)$/\1/p' | head -n 1 || true
}
kpkg=$(kernel_pkg)
if [[ -z $kpkg && $(id -u) -eq 0 ]] && ! ls -d "$cache"/linux-image-6.1.*-amd64/ready >/dev/null 2>&1; then
  note "no apt lists name linux-image-amd64: apt-get update"
  apt-get update -qq >&2 || true
  kpkg=$(kernel_pkg)
fi
if [[ -z $kpkg ]]; then
  # Offline or no apt lists: the newest kernel already in the cache.
  kpkg=$(cd "$cache" && ls -d linux-image-6.1.*-amd64 2>/dev/null | sort -V | tail -n 1 || true)
  [[ -n $kpkg && -f $cache/$kpkg/ready ]] ||
    die "apt-cache depends linux-image-amd64 names no linux-image-6.1.*-amd64 (run apt-get update) and the cache $cache has none"
fi
kdir="$cache/$kpkg"
# Unpacks the kernel package into $cache/tmp/x and sets mroot (its /lib/modules/VERSION).
# Returns 1 (and says why) when it cannot.
fetch_kernel_pkg() {
  rm -rf "$cache/tmp"
  mkdir -p "$cache/tmp/x"
  ( cd "$cache/tmp" && apt-get download "$kpkg" ) >&2 || { note "apt-get download $kpkg failed"; return 1; }
  dpkg -x "$cache"/tmp/"$kpkg"_*.deb "$cache/tmp/x" || { note "dpkg -x of $kpkg failed"; return 1; }
  mroot=$(ls -d "$cache"/tmp/x/lib/modules/* | head -n 1)
}
# Copies module $1 from $mroot into $kdir/modules/$1.ko, uncompressed; returns 0 when
# copied or built in, 1 when the package does not have it.
copy_module() {
  local m=$1 pat f
  # Module files use '-' or '_' interchangeably with the names above.
  pat=$(echo "$m" | sed 's/[-_]/[-_]/g')
  f=$(find "$mroot/kernel" -regextype posix-extended -regex ".*/${pat}\.ko(\.xz|\.zst|\.gz)?" | head -n 1)
  if [[ -z $f ]]; then
    grep -Eq "/${pat}\.ko$" "$kdir/modules.builtin" && { note "$m is built in"; return 0; }
    return 1
  fi
  case $f in
    *.ko.xz) xz -dc "$f" > "$kdir/modules/$m.ko" ;;
    *.ko.zst) zstd -dqc "$f" > "$kdir/modules/$m.ko" ;;
    *.ko.gz) gzip -dc "$f" > "$kdir/modules/$m.ko" ;;
    *) cp "$f" "$kdir/modules/$m.ko" ;;
  esac
}
copy_optional_modules() {
  local m
  for m in "${optional_modules[@]}"; do
    copy_module "$m" || note "optional module $m is not in $kpkg (its checks will fail)"
  done
  printf '%s\n' "${optional_modules[@]}" > "$kdir/optional.checked"
}
# Every optional module was looked for in this cache's kernel.
optional_checked() {
  local m
  [[ -f $kdir/optional.checked ]] || return 1
  for m in "${optional_modules[@]}"; do grep -qx -- "$m" "$kdir/optional.checked" || return 1; done
}
if [[ ! -f $kdir/ready ]]; then
  note "fetching $kpkg into $cache (once)"
  rm -rf "$kdir"
  mkdir -p "$kdir/modules"
  fetch_kernel_pkg || die "cannot fetch $kpkg"
  cp "$cache"/tmp/x/boot/vmlinuz-* "$kdir/vmlinuz" || die "$kpkg has no /boot/vmlinuz-*"
  cp "$mroot/modules.builtin" "$kdir/" 2>/dev/null || : > "$kdir/modules.builtin"
  for m in "${modules[@]}"; do
    copy_module "$m" || die "module $m not found in $kpkg"
  done
  copy_optional_modules
  rm -rf "$cache/tmp"
  echo "$kpkg" > "$kdir/ready"
elif ! optional_checked; then
  # A cache made before the optional modules: add them, leaving the rest as it is.
  note "adding ${optional_modules[*]} to the cached $kpkg (once)"
  if fetch_kernel_pkg; then
    copy_optional_modules
  else
    note "running without ${optional_modules[*]} (offline?); the next run tries again"
  fi
  rm -rf "$cache/tmp"
fi

# --- VM: the initramfs ------------------------------------------------------------------
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
ird="$work/initrd"
mkdir -p "$ird"/{bin,dev,proc,sys,mnt,out,lib/modules}
cp /bin/busybox "$ird/bin/busybox"
: > "$ird/modules.list"
: > "$ird/modules.optional"
for m in "${modules[@]}"; do
  [[ -f $kdir/modules/$m.ko ]] || continue  # built in
  cp "$kdir/modules/$m.ko" "$ird/lib/modules/"
  echo "$m" >> "$ird/modules.list"
done
for m in "${optional_modules[@]}"; do
  [[ -f $kdir/modules/$m.ko ]] || continue  # built in or not in the package
  cp "$kdir/modules/$m.ko" "$ird/lib/modules/"
  echo "$m" >> "$ird/modules.optional"
done
# The module files are copied: another run may now update the cache.
flock -u 9
cat > "$ird/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
fail() {
  echo "GYRO-VM-FAIL: $*"
  [ -d /out/.gyro-vm ] && echo "$*" > /out/.gyro-vm/init-error
  sync
  poweroff -f
}
for m in $(cat /modules.list); do
  insmod "/lib/modules/$m.ko" || fail "insmod $m"
done
for m in $(cat /modules.optional); do
  insmod "/lib/modules/$m.ko" || echo "insmod $m failed" >> /optional-failed
done
o9p=trans=virtio,version=9p2000.L,msize=262144
mount -t 9p -o "$o9p" out /out || fail "cannot mount the out share"
[ -f /optional-failed ] && cp /optional-failed /out/.gyro-vm/optional-failed
mount -t 9p -o "$o9p,ro,cache=loose" hostroot /mnt || fail "cannot mount the host root"
. /out/.gyro-vm/vm.env
m=/mnt
mount -t proc proc $m/proc || fail "mount proc"
mount -t sysfs sys $m/sys || fail "mount sys"
mount -t devtmpfs dev $m/dev || fail "mount dev"
mkdir -p $m/dev/pts $m/dev/shm
ln -sf /proc/self/fd $m/dev/fd
ln -sf /proc/self/fd/0 $m/dev/stdin
ln -sf /proc/self/fd/1 $m/dev/stdout
ln -sf /proc/self/fd/2 $m/dev/stderr
mount -t devpts devpts $m/dev/pts
mount -t tmpfs shm $m/dev/shm
# The host folders the run needs (the repository, the working folder, GYRO_VCAN_KEEP) stay
# visible when they lie under a folder that gets a tmpfs: a clone in /tmp, say.  They are
# bound aside first (a 9p tag cannot be mounted twice) and bound back over the tmpfs.
keep_n=0
for k in $GYRO_KEEP; do
  case "$k" in /tmp/*|/var/tmp/*|/run/*) ;; *) continue ;; esac
  [ -d "$m$k" ] || continue
  keep_n=$((keep_n + 1))
  mkdir -p "/keep/$keep_n" && mount -o bind "$m$k" "/keep/$keep_n" || fail "cannot keep $k"
  echo "$keep_n $k" >> /keep.list
done
for d in /tmp /var/tmp /run; do
  [ -d "$m$d" ] && { mount -t tmpfs tmp "$m$d" || fail "tmpfs on $d"; }
done
chmod 1777 $m/tmp $m/var/tmp 2>/dev/null
[ -f /keep.list ] && while read -r n k; do
  mkdir -p "$m$k" && mount -o bind "/keep/$n" "$m$k" || fail "cannot keep $k visible"
done < /keep.list
# OUTDIR under /tmp, /var/tmp or /run: make its mount point on the tmpfs.
[ -d "$m$GYRO_OUT" ] || mkdir -p "$m$GYRO_OUT" 2>/dev/null
mount -o bind /out "$m$GYRO_OUT" || fail "cannot bind the out share onto $GYRO_OUT"
# Interfaces with the host's ip(8) (busybox ip has no "type vcan").
chroot $m /bin/bash -c "$GYRO_SETUP" > /out/.gyro-vm/setup.log 2>&1 || fail "vcan setup: $(cat /out/.gyro-vm/setup.log)"
echo "GYRO-VM: running"
cut -d' ' -f1 /proc/uptime > /out/.gyro-vm/uptime-start
chroot $m /usr/bin/env GYRO_IN_VM=1 /bin/bash "$GYRO_OUT/.gyro-vm/run.sh" > /out/.gyro-vm/output.log 2>&1
rc=$?
cut -d' ' -f1 /proc/uptime > /out/.gyro-vm/uptime-end
echo $rc > /out/.gyro-vm/rc
sync
umount "$m$GYRO_OUT" 2>/dev/null
umount /out 2>/dev/null
poweroff -f
INIT
chmod +x "$ird/init"

setup_cmd="set -e; ip=\$(command -v ip); "
for spec in $ifaces; do
  name=${spec%%:*}; mtu=${spec#*:}; [[ $mtu == "$spec" ]] && mtu=72
  setup_cmd+="\$ip link add dev $name type vcan; \$ip link set dev $name mtu $mtu; \$ip link set dev $name up; "
done
{
  printf 'GYRO_OUT=%q\n' "$outdir"
  keep="$repo_root $(pwd -P) ${GYRO_VCAN_KEEP:-}"
  printf 'GYRO_KEEP=%q\n' "$keep"
  printf 'GYRO_SETUP=%q\n' "$setup_cmd"
} > "$state/vm.env"
( cd "$ird" && find . | cpio -o -H newc --quiet | gzip -1 ) > "$work/initrd.gz" || die "cpio failed"

# --- VM: boot ----------------------------------------------------------------------------
accel=(-accel tcg -cpu "${GYRO_VCAN_CPU:-max}")
accel_name=TCG
if [[ -r /dev/kvm && -w /dev/kvm ]]; then accel=(-accel kvm -cpu host); accel_name=KVM; fi
note "booting $kpkg under $accel_name (timeout ${vm_timeout} s)"
t_boot=$(date +%s.%N)
set +e
timeout -k 10 "$vm_timeout" qemu-system-x86_64 "${accel[@]}" -m "$mem" -smp 2 -nographic -no-reboot \
  -kernel "$kdir/vmlinuz" -initrd "$work/initrd.gz" \
  -append "console=ttyS0 quiet panic=-1" -nic none \
  -virtfs local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap \
  -virtfs "local,path=$outdir,mount_tag=out,security_model=none" \
  < /dev/null > "$state/console.log" 2>&1
qrc=$?
set -e
t_end=$(date +%s.%N)
secs() { awk -v a="$1" -v b="$2" 'BEGIN{printf "%.1f", b-a}'; }

if [[ ! -f $state/rc ]]; then
  why="the VM did not finish"
  [[ $qrc -eq 124 || $qrc -eq 137 ]] && why="the VM timed out after ${vm_timeout} s"
  [[ -f $state/init-error ]] && why="VM init failed: $(cat "$state/init-error")"
  [[ -f $state/output.log ]] && { echo "--- COMMAND output so far ---" >&2; cat "$state/output.log" >&2; }
  echo "--- VM console (last 40 lines of $state/console.log) ---" >&2
  tail -n 40 "$state/console.log" >&2
  die "$why (qemu exit $qrc)"
fi
rc=$(cat "$state/rc")
cat "$state/output.log"
up0=$(cat "$state/uptime-start" 2>/dev/null || echo 0)
up1=$(cat "$state/uptime-end" 2>/dev/null || echo 0)
note "VM run ($accel_name, load $(cut -d' ' -f1 /proc/loadavg)): exit $rc; guest boot to COMMAND $up0 s," \
     "COMMAND $(awk -v a="$up0" -v b="$up1" 'BEGIN{printf "%.1f", b-a}') s; qemu wall $(secs "$t_boot" "$t_end") s," \
     "total $(secs "$t_start" "$t_end") s"
exit "$rc"
