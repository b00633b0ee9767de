#!/bin/sh
# PID 1 of the harness VM (hw_sim/vm/boot.py boots it): the root is the host's, read-only over
# 9p. Mount what a system needs, mount the writable results share, run the guest checks, print
# the marker the host waits for, power off. Whatever happens, the guest powers off.
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

arg() { sed -n "s/.*facear\.$1=\([^ ]*\).*/\1/p" /proc/cmdline; }
off() { sync; echo o > /proc/sysrq-trigger; sleep 60; }

mountpoint -q /proc || mount -t proc proc /proc
mountpoint -q /sys || mount -t sysfs sysfs /sys
mountpoint -q /dev || mount -t devtmpfs devtmpfs /dev
mkdir -p /dev/pts /dev/shm
mountpoint -q /dev/pts || mount -t devpts devpts /dev/pts
mountpoint -q /dev/shm || mount -t tmpfs -o mode=1777 shm /dev/shm
mountpoint -q /run || mount -t tmpfs -o mode=755 run /run
mkdir -p /run/home /run/tmp
echo 1 > /proc/sys/kernel/sysrq

RESULTS=$(arg results)
PY=$(arg python)
REPO=$(arg repo)
if ! mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 results "$RESULTS"; then
    echo "FACEAR-VM-DONE rc=97 (cannot mount the results share on $RESULTS)"
    off
fi
echo "FACEAR-GUEST-UP uptime=$(cut -d' ' -f1 /proc/uptime) kernel=$(uname -r)"

export HOME=/run/home TMPDIR=/run/tmp PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
export PYTHONPATH="$REPO" LANG=C.UTF-8
cd "$REPO" && "$PY" -m hw_sim.vm.guest "$RESULTS/plan.json" > "$RESULTS/runner.log" 2>&1
rc=$?
echo "FACEAR-VM-DONE rc=$rc uptime=$(cut -d' ' -f1 /proc/uptime)"
off
