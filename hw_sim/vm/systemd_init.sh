#!/bin/sh
# PID 1 of the systemd boot (hw_sim/vm/systemd_boot.py boots it): build an overlay root out of
# the image share (what `facear install-service --root IMAGE` installed: /opt/facear, the
# unit, the udev rules, the config) on top of the host's read-only root, with a tmpfs for
# what the system writes; copy the test's layer into it (masks, the checks unit, kernel
# modules to load); then exec systemd as PID 1 in that root. The checks unit prints
# FACEAR-VM-DONE and powers off. Whatever fails before systemd runs, the guest powers off
# with a marker.
export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

arg() { sed -n "s/.*facear\.$1=\([^ ]*\).*/\1/p" /proc/cmdline; }
fail() { echo "FACEAR-VM-DONE rc=$1 ($2)"; sync; echo o > /proc/sysrq-trigger; sleep 60; }

mountpoint -q /proc || mount -t proc proc /proc
mountpoint -q /sys || mount -t sysfs sysfs /sys
mountpoint -q /dev || mount -t devtmpfs devtmpfs /dev
mount -t tmpfs -o mode=755 run /run
echo 1 > /proc/sys/kernel/sysrq

RESULTS=$(arg results)
O=/run/overlay
R=$O/root
mkdir -p $O/image $O/upper $O/work $R
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,ro image $O/image \
    || fail 96 "cannot mount the image share"
modprobe overlay || fail 95 "no overlay module"
# the image's own 9p mount is a file system of its own: a lower layer apart from the root's
mount -t overlay overlay -o lowerdir=$O/image:/,upperdir=$O/upper,workdir=$O/work $R \
    || fail 94 "cannot mount the overlay root"
mkdir -p "$R$RESULTS"
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 results "$R$RESULTS" \
    || fail 97 "cannot mount the results share on $RESULTS"
cp -a "$R$RESULTS/layer/." "$R/" || fail 93 "cannot copy the test layer"
echo "FACEAR-GUEST-UP uptime=$(cut -d' ' -f1 /proc/uptime) kernel=$(uname -r) init=systemd"
exec chroot $R /lib/systemd/systemd --system
