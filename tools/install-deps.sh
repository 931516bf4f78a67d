#!/usr/bin/env bash
# Install gyro-hil build/runtime dependencies on Debian 12 (bookworm).
#
# Usage: bash tools/install-deps.sh
#
# Checks every package in PACKAGES with dpkg-query; if any are missing, runs
# `apt-get update` once and installs only the missing ones. Uses sudo only when
# not running as root and sudo is available. Works on a fresh minimal Debian 12
# (no sudo, no ca-certificates: apt uses the
# machine's own sources).
#
# To add a dependency, append its Debian package name to PACKAGES below.
set -euo pipefail

PACKAGES=(
    # --- build toolchain ---
    build-essential
    cmake
    pkg-config
    # --- C++ libraries (find_package / pkg_check_modules in CMakeLists.txt) ---
    libeigen3-dev
    libfftw3-dev
    libboost-dev
    libcli11-dev
    libtomlplusplus-dev
    nlohmann-json3-dev
    libgtest-dev
    libbenchmark-dev
    # --- runtime / plots / peer scripts ---
    python3
    python3-numpy
    python3-scipy
    python3-matplotlib
    # --- lot studies on a Dask cluster (tools/lot/lot_dask.py; dask-scheduler, dask-worker) ---
    python3-distributed
    # --- vcan tier (tools/vcan/run-in-vm.sh: SocketCAN in a QEMU VM) ---
    qemu-system-x86
    busybox-static
    cpio
    can-utils
    iproute2
    # --- diagnostics: independent candump reader and DBC check, latency reference ---
    python3-can
    python3-canmatrix
    rt-tests
    # --- reliability: libFuzzer targets (tests/fuzz; clang 14 and its runtime libraries,
    #     libclang_rt.fuzzer-x86_64.a / asan / ubsan are in libclang-rt-14-dev) ---
    clang
    libclang-rt-14-dev
)

is_installed() {
    # "install ok installed" is the only state that means the package is usable.
    local status
    status=$(dpkg-query -W -f='${Status}' "$1" 2>/dev/null) || return 1
    [[ "$status" == "install ok installed" ]]
}

missing=()
for pkg in "${PACKAGES[@]}"; do
    if ! is_installed "$pkg"; then
        missing+=("$pkg")
    fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
    echo "install-deps: all dependencies present"
    exit 0
fi

SUDO=()
if [[ $(id -u) -ne 0 ]]; then
    if command -v sudo >/dev/null 2>&1; then
        SUDO=(sudo)
    else
        echo "install-deps: missing packages: ${missing[*]}" >&2
        echo "install-deps: not root and sudo not found; run as root" >&2
        exit 1
    fi
fi

echo "install-deps: installing: ${missing[*]}"
"${SUDO[@]}" apt-get update
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y --no-install-recommends "${missing[@]}"

# Verify, so a silently skipped package fails here rather than in cmake.
still_missing=()
for pkg in "${missing[@]}"; do
    is_installed "$pkg" || still_missing+=("$pkg")
done
if [[ ${#still_missing[@]} -ne 0 ]]; then
    echo "install-deps: failed to install: ${still_missing[*]}" >&2
    exit 1
fi
echo "install-deps: installed: ${missing[*]}"
