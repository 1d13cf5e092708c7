#!/bin/sh
# Guest /init of the vcan VM (busybox sh, PID 1). Packed by cargo xtask vm
# (xtask/src/initramfs.rs), which also reads the protocol below (xtask/src/report.rs).
#
# Protocol with the host, one line each on the console (ttyS0):
#   @@PMSM-VM BOOT ...                  the guest is up
#   @@PMSM-VM SETUP-FAILED <why>        modules or vcan could not be set up
#   @@PMSM-VM BEGIN <name>              one suite entry starts
#   @@PMSM-VM END <name> rc=<n> secs=<s>  it ended with that exit code
#   @@PMSM-VM SUITE-DONE passed=<n> failed=<n>
#   @@PMSM-VM OUTPUT bytes=<n> md5=<hex>  the tar.gz of /out was written to ttyS1
#   @@PMSM-VM POWEROFF uptime=<s>
# The host trusts only BEGIN/END pairs it can see; everything else is a hint.

export PATH=/payload/bin:/usr/bin:/bin:/sbin
export HOME=/root
export RUST_BACKTRACE=1
export PMSM_VM=1
export PMSM_VCAN=vcan0
export PMSM_VCAN2=vcan1

marker() { echo "@@PMSM-VM $*"; }

# Uptime in centiseconds: enough to time entries without a date with %N.
uptime_cs() {
    read -r up _ </proc/uptime
    echo "${up%.*}${up#*.}"
}

secs_since() {
    now=$(uptime_cs)
    d=$((now - $1))
    printf '%d.%02d' $((d / 100)) $((d % 100))
}

halt() {
    sync
    marker "POWEROFF uptime=$(cut -d' ' -f1 /proc/uptime)"
    poweroff -f
    # poweroff -f does not return; if it ever does, panic=-1 and -no-reboot end qemu.
    exit 1
}

mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev 2>/dev/null
mkdir -p /dev/shm /tmp /out /root
mount -t tmpfs -o mode=1777 tmp /tmp
mount -t tmpfs -o mode=1777 shm /dev/shm
exec </dev/null >/dev/console 2>&1

# shellcheck disable=SC1091
. /payload/env

marker "BOOT kernel=$(uname -r) uptime=$(cut -d' ' -f1 /proc/uptime) cpus=$(grep -c ^processor /proc/cpuinfo)"

# Modules in dependency order, resolved on the host.
while read -r module; do
    [ -n "$module" ] || continue
    if ! insmod "/lib/modules/$module.ko"; then
        marker "SETUP-FAILED insmod $module"
        halt
    fi
done </payload/modules.order

ip link set lo up
for ifname in vcan0 vcan1; do
    # mtu 72 makes the interface CAN FD capable; classical sockets work unchanged.
    if ! { ip link add dev "$ifname" type vcan &&
        ip link set "$ifname" mtu 72 &&
        ip link set "$ifname" up; }; then
        marker "SETUP-FAILED vcan $ifname"
        halt
    fi
done
ip link show vcan0

passed=0
failed=0
# Each line: <kind> <name> <path> [args...]; kind is rust or script.
while read -r kind name path args; do
    [ -n "$kind" ] || continue
    out="/out/$name"
    mkdir -p "$out"
    marker "BEGIN $name"
    start=$(uptime_cs)
    case "$kind" in
    rust) cmd="$path" ;;
    script) cmd="sh $path" ;;
    *)
        echo "unknown entry kind $kind"
        cmd=false
        ;;
    esac
    # shellcheck disable=SC2086 # args are word-split on purpose
    (cd "$out" && PMSM_VM_OUT="$out" exec timeout "$PMSM_VM_TEST_TIMEOUT" $cmd $args) </dev/null
    rc=$?
    if [ "$rc" -eq 0 ]; then
        passed=$((passed + 1))
    else
        failed=$((failed + 1))
    fi
    marker "END $name rc=$rc secs=$(secs_since "$start")"
done </payload/suite.run
marker "SUITE-DONE passed=$passed failed=$failed"

# Outputs go back as a gzip'd tar on the second serial port, raw (no newline mangling).
if stty -F /dev/ttyS1 raw -echo 2>/dev/null; then
    (cd /out && tar -czf /tmp/out.tar.gz .)
    bytes=$(wc -c </tmp/out.tar.gz)
    sum=$(md5sum </tmp/out.tar.gz | cut -d' ' -f1)
    cat /tmp/out.tar.gz >/dev/ttyS1
    marker "OUTPUT bytes=$bytes md5=$sum"
else
    marker "OUTPUT-FAILED no ttyS1"
fi
halt
