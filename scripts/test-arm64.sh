#!/usr/bin/env bash
# `make test-arm64`: the README's set-up and two commands in a Debian 12 arm64 root run under
# qemu-user, on an x86_64 (or any) Debian host, as root: shows that the arm64 wheels install
# and run (docs/arm64.md).
#
#   1. debootstrap --foreign (first stage, host tools), then the second stage inside the root
#      under qemu-aarch64-static; binfmt_misc is mounted and qemu-aarch64 registered here
#      when the host has neither (and unregistered again at the end)
#   2. the host's apt sources, pip configuration and certificate bundle are copied in (pip
#      inside the root uses the same index and proxy certificate as the host)
#   3. inside: scripts/setup.sh (the README's set-up), `facear synth` of a short clip,
#      `facear track` on it, `facear render`; then `apt-get -s` of the test list for arm64
#
# ARM64_ROOT (default /var/tmp/facear-arm64/root) is kept between runs: a finished root skips
# step 1. It is never removed while something is mounted inside it (/proc, /dev, /sys).
# ARM64_EXTRA_PIP, ARM64_EXTRA_PIP_NODEPS: more packages pip installs into the root's .venv
# after the set-up (the second list with --no-deps).
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$(pwd)
ROOT=${ARM64_ROOT:-/var/tmp/facear-arm64/root}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
QEMU=/usr/bin/qemu-aarch64-static
[ "$(id -u)" -eq 0 ] || { echo "test-arm64: needs root (debootstrap, chroot, binfmt_misc)" >&2; exit 2; }

t0=$(date +%s)
step() { echo "test-arm64: [$(($(date +%s) - t0)) s] $*" >&2; }

for pkg in debootstrap qemu-user-static; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || {
        step "installing $pkg"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends --no-upgrade "$pkg"
    }
done

# --- binfmt_misc: qemu-aarch64 runs the root's aarch64 ELF binaries -------------------------
registered_here=0
BINFMT=/proc/sys/fs/binfmt_misc
[ -e "$BINFMT/register" ] || mount -t binfmt_misc binfmt_misc "$BINFMT"
if [ ! -e "$BINFMT/qemu-aarch64" ]; then
    # magic/mask of an aarch64 ELF executable (as in Debian's qemu-user-binfmt); F: the host
    # opens the interpreter now, so the root needs no copy of it
    printf '%s' ':qemu-aarch64:M::\x7fELF\x02\x01\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x02\x00\xb7\x00:\xff\xff\xff\xff\xff\xff\xff\x00\xff\xff\xff\xff\xff\xff\xff\xff\xfe\xff\xff\xff:'"$QEMU"':F' \
        > "$BINFMT/register"
    registered_here=1
fi

mounted=()
cleanup() {
    for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount -l "${mounted[$i]}" 2>/dev/null || true; done
    [ "$registered_here" -eq 0 ] || echo -1 > "$BINFMT/qemu-aarch64" || true
    [ -z "${CPUINFO:-}" ] || rm -f "$CPUINFO"
}
trap cleanup EXIT

# --- the root -------------------------------------------------------------------------------
if [ ! -e "$ROOT/.facear-stage2" ]; then
    if findmnt -rn -o TARGET | grep -q "^$ROOT/"; then
        echo "test-arm64: $ROOT has mounts inside (an interrupted run?): umount them first" >&2
        exit 1
    fi
    rm -rf "$ROOT"
    mkdir -p "$ROOT"
    s=$(date +%s)
    step "debootstrap first stage (arm64, bookworm)"
    debootstrap --arch=arm64 --foreign bookworm "$ROOT" "$MIRROR" > "$ROOT.stage1.log"
    step "first stage: $(($(date +%s) - s)) s; second stage under qemu-aarch64"
    s=$(date +%s)
    chroot "$ROOT" /debootstrap/debootstrap --second-stage > "$ROOT.stage2.log"
    step "second stage: $(($(date +%s) - s)) s"
    touch "$ROOT/.facear-stage2"
fi

for fs in proc sys dev dev/pts; do
    mkdir -p "$ROOT/$fs"
    mount --bind "/$fs" "$ROOT/$fs"
    mounted+=("$ROOT/$fs")
done
# qemu-user shows the guest the host's /proc/cpuinfo; LiteRT's cpuinfo library, parsing an
# x86 one as an arm64 one, crashes the first invoke (SIGSEGV, with or without XNNPACK). A real
# board has its own: the root sees a Raspberry Pi 4's (four Cortex-A72, ARMv8.0 with NEON).
CPUINFO=$(mktemp)
for cpu in 0 1 2 3; do
    printf 'processor\t: %s\nBogoMIPS\t: 108.00\nFeatures\t: fp asimd evtstrm crc32 cpuid\n' "$cpu"
    printf 'CPU implementer\t: 0x41\nCPU architecture: 8\nCPU variant\t: 0x0\nCPU part\t: 0xd08\n'
    printf 'CPU revision\t: 3\n\n'
done > "$CPUINFO"
mount --bind "$CPUINFO" "$ROOT/proc/cpuinfo"
mounted+=("$ROOT/proc/cpuinfo")
cp /etc/resolv.conf "$ROOT/etc/resolv.conf"
if [ -d /etc/apt/sources.list.d ] && ls /etc/apt/sources.list.d/*.sources > /dev/null 2>&1; then
    rm -f "$ROOT/etc/apt/sources.list"
    cp /etc/apt/sources.list.d/*.sources "$ROOT/etc/apt/sources.list.d/"
fi

# pip's configuration files and the certificate bundles they or PIP_* name, at the same paths
for f in /etc/pip.conf /etc/xdg/pip "$HOME/.config/pip" "$HOME/.pip" /etc/ssl/certs/ca-certificates.crt \
    "${PIP_CERT:-}" "${REQUESTS_CA_BUNDLE:-}" "${SSL_CERT_FILE:-}" \
    "$(python3 -m pip config get global.cert 2>/dev/null || true)"; do
    [ -n "$f" ] && [ -e "$f" ] || continue
    mkdir -p "$ROOT$(dirname "$f")"
    cp -rL "$f" "$ROOT$(dirname "$f")/"
done

# the host's certificate bundle once more, where the root's own ca-certificates package (the
# set-up's apt step may install it) does not overwrite it: pip inside is pointed at it
HOST_CA=${PIP_CERT:-$(python3 -m pip config get global.cert 2>/dev/null || echo /etc/ssl/certs/ca-certificates.crt)}
cp -L "$HOST_CA" "$ROOT/etc/facear-host-ca.crt"

# the working tree as the user would have it (tracked and untracked, not ignored files)
rm -rf "$ROOT/opt/facear-src"
mkdir -p "$ROOT/opt/facear-src"
git ls-files -z -co --exclude-standard | tar -c --null -T - | tar -x -C "$ROOT/opt/facear-src"

inside() {
    chroot "$ROOT" /usr/bin/env -u PIP_FIND_LINKS HOME=/root PATH=/usr/sbin:/usr/bin:/sbin:/bin \
        PIP_CERT=/etc/facear-host-ca.crt REQUESTS_CA_BUNDLE=/etc/facear-host-ca.crt "$@"
}

step "inside: uname -m = $(inside uname -m), $(inside cat /etc/debian_version)"
step "inside: what the set-up's apt step will install on this fresh root (apt-get -s)"
inside bash -c 'apt-get update -q > /dev/null && cd /opt/facear-src && apt-get install -s \
    --no-install-recommends --no-upgrade $(bash scripts/setup.sh --list) | grep -E "newly installed"; \
    apt-get install --assume-no --no-install-recommends --no-upgrade $(bash scripts/setup.sh --list) \
    2>/dev/null | grep -E "Need to get|After this operation"' >&2 || true
s=$(date +%s)
step "inside: scripts/setup.sh (the README's set-up)"
inside bash -c 'cd /opt/facear-src && bash scripts/setup.sh'
step "set-up: $(($(date +%s) - s)) s"
if [ -n "${ARM64_EXTRA_PIP:-}" ]; then
    step "inside: pip install $ARM64_EXTRA_PIP"
    # shellcheck disable=SC2086
    inside /opt/facear-src/.venv/bin/python -m pip install -q $ARM64_EXTRA_PIP
fi
if [ -n "${ARM64_EXTRA_PIP_NODEPS:-}" ]; then
    step "inside: pip install --no-deps $ARM64_EXTRA_PIP_NODEPS"
    # shellcheck disable=SC2086
    inside /opt/facear-src/.venv/bin/python -m pip install -q --no-deps $ARM64_EXTRA_PIP_NODEPS
fi
inside /opt/facear-src/.venv/bin/python -m pip list 2>/dev/null |
    grep -iE '^(numpy|opencv|dlib|moderngl|glcontext|scipy|scikit-image|gpiod|pyserial|python-osc|segno|ai-edge|face-detection|face-recognition)' >&2 || true
if [ -n "${ARM64_EXTRA_PIP:-}${ARM64_EXTRA_PIP_NODEPS:-}" ]; then
    step "inside: the LiteRT interpreter loads"
    inside /opt/facear-src/.venv/bin/python -c \
        'from ai_edge_litert.interpreter import Interpreter; print("ai_edge_litert: Interpreter ok")' >&2 || true
fi

run() { step "inside: $*"; inside bash -c "cd /tmp && $*"; }
s=$(date +%s)
run "/opt/facear-src/.venv/bin/facear synth --scenario step /tmp/step.mkv"
run "/opt/facear-src/.venv/bin/facear track /tmp/step.mkv --calibrate-frames 30 --out /tmp/step.jsonl"
inside /opt/facear-src/.venv/bin/python - <<'EOF' >&2
import json
rows = [json.loads(line) for line in open("/tmp/step.jsonl")]
faces = sum(r["face"] for r in rows)
jaw = [round(r["weights"].get("jawOpen", 0.0), 2) for r in rows]
print(f"track: {len(rows)} records, {faces} with a face; jawOpen at frames 15/45/75: "
      f"{jaw[15]} {jaw[45]} {jaw[75]} (the clip opens the jaw over frames 30-59)")
EOF
# softpipe: llvmpipe's LLVM JIT crashes under qemu-user (SIGSEGV in the emulator); a real
# arm64 board is expected to run llvmpipe (untested here). Both are Mesa's software rasterisers behind the same EGL/OSMesa.
run "GALLIUM_DRIVER=softpipe /opt/facear-src/.venv/bin/facear render --weights jawOpen=1 --out /tmp/face.png && ls -l /tmp/face.png"
run "GALLIUM_DRIVER=softpipe /opt/facear-src/.venv/bin/facear check || true"
step "commands: $(($(date +%s) - s)) s"

step "inside: the test toolchain resolves on arm64 (apt-get -s)"
inside bash -c 'cd /opt/facear-src && apt-get install -s --no-install-recommends --no-upgrade \
    $(bash scripts/setup.sh --list --test) | grep -E "newly installed|^E:"'
step "done in $(($(date +%s) - t0)) s"
