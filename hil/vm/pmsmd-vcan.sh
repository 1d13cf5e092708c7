#!/bin/sh
# Guest test: the service over vcan. pmsm-emu (free-running, SCHED_FIFO 79) and
# `pmsmd --can` (its loop at SCHED_FIFO 80) on one vcan, driven by pmsmctl as a user would:
# enable, speed 1000 --wait, load 2, status, monitor for a second, a controller switch at
# steady state, quick stop, disable, then SIGTERM. The daemon must stay up throughout, end
# with exit 0, and remove its socket; what the motor did is checked from status and
# telemetry (here) and from the files this leaves for check-pmsmd-vcan.sh (host).
set -u

out="${PMSM_VM_OUT:-/tmp/pmsmd-vcan}"
iface="${PMSM_VCAN:-vcan0}"
sock=/tmp/pmsmd-vcan.sock
mkdir -p "$out"

fail() {
    echo "pmsmd-vcan: FAIL: $*"
    [ -f "$out/pmsmd.log" ] && tail -n 30 "$out/pmsmd.log"
    exit 1
}
ctl() { pmsmctl --socket "$sock" "$@"; }

emu=
daemon=
trap 'kill $emu $daemon 2>/dev/null' EXIT
# The drive, then pmsmd once the drive listens, until pmsmd answers status.
. "${PMSM_START_SERVICE:-/payload/share/start-service.sh}"
start_drive_and_daemon

ctl enable || fail "enable"
ctl speed 1000 --wait --timeout 30 >"$out/speed.txt" || fail "speed 1000 --wait"
cat "$out/speed.txt"
ctl load 2 || fail "load 2"
sleep 1
ctl status --json >"$out/status-loaded.json" || fail "status --json"
ctl monitor --seconds 1 --lines >"$out/monitor.txt" || fail "monitor"
[ -s "$out/monitor.txt" ] || fail "monitor printed nothing"
ctl controller ftc-ftdo-plus || fail "controller switch"
ctl monitor --seconds 1 --lines >"$out/monitor-switch.txt" || fail "monitor after the switch"
ctl status --json >"$out/status-switched.json" || fail "status after the switch"
ctl stop || fail "quick stop"
ctl disable || fail "disable"
ctl status --json >"$out/status-end.json" || fail "status at the end"
kill -0 "$daemon" 2>/dev/null || fail "pmsmd is gone"

kill -TERM "$daemon"
wait "$daemon"
rc=$?
[ "$rc" -eq 0 ] || fail "pmsmd exited $rc after SIGTERM"
[ ! -e "$sock" ] || fail "the socket is still there after SIGTERM"
kill "$emu" 2>/dev/null
wait "$emu" 2>/dev/null
echo "pmsmd-vcan: PASS"
