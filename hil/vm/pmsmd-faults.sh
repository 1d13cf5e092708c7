#!/bin/sh
# Guest test: a pmsmd session over vcan through faults from a third process (issue 11).
# pmsm-emu free-running and `pmsmd --can` on one vcan; enable, speed 1000 --wait, then
#  a. the link down for 1 s and up again: pmsmd in Fault(interface-down) with the gates off,
#     both processes alive and pmsmd answering status throughout; clear, enable,
#     speed 1000 --wait: back in control;
#  b. a cangen flood of foreign ids (outside the id map, docs/protocol.md): no fault, in
#     band; then a second of random ids, lengths and data (ours included): control kept,
#     or a fault reported, never a silently wrong state;
#  c. hand-made frames on the drive's ids (wrong lengths, bad CRC-16s, a stale sequence):
#     counted, none acted on;
#  d. pmsmd and a new pmsm-emu started with `--inject drop=0.01,length=0.002,seed=7` (1 %
#     of the drive's frames lost at the source, 0.2 % with another DLC): control kept for
#     a second, the losses in lost_feedback and the bad lengths in bad_frames (files in d/).
# Each step leaves status JSON files (and the guest's uptime in ms at each event) for
# check-pmsmd-faults.sh (host), which asserts the cases and prints the figures.
set -u

out="${PMSM_VM_OUT:-/tmp/pmsmd-faults}"
iface="${PMSM_VCAN:-vcan0}"
sock=/tmp/pmsmd-faults.sock
mkdir -p "$out"
: >"$out/events.txt"

fail() {
    echo "pmsmd-faults: FAIL: $*"
    [ -f "$out/pmsmd.log" ] && tail -n 30 "$out/pmsmd.log"
    [ -f "$out/emu.txt" ] && tail -n 10 "$out/emu.txt"
    exit 1
}
ctl() { pmsmctl --socket "$sock" "$@"; }
# The guest's uptime in ms (10 ms resolution).
now_ms() { read -r up _ </proc/uptime && echo "${up%.*}${up#*.}0"; }
event() { echo "$1 $(now_ms)" >>"$out/events.txt"; }
alive() {
    kill -0 "$daemon" 2>/dev/null || fail "pmsmd is gone ($1)"
    kill -0 "$emu" 2>/dev/null || fail "pmsm-emu is gone ($1)"
}
status() { ctl status --json >"$out/$1.json" || fail "status ($1)"; }
# Clears (retried while a cause is still present), enables and waits in band.
recover() {
    tries=0
    until ctl clear >>"$out/recover-$1.txt" 2>&1; do
        tries=$((tries + 1))
        [ "$tries" -lt 50 ] || fail "clear refused 50 times ($1)"
        sleep 0.1
    done
    ctl enable >>"$out/recover-$1.txt" 2>&1 || {
        # A trip reported after the clear (the drive's DriveStatus comes every 20 ms):
        # clear once more.
        sleep 0.2
        ctl clear >>"$out/recover-$1.txt" 2>&1 || fail "second clear ($1)"
        ctl enable >>"$out/recover-$1.txt" 2>&1 || fail "enable ($1)"
    }
    ctl speed 1000 --wait --timeout 30 >"$out/speed-$1.txt" || fail "speed 1000 --wait ($1)"
    event "$1-in-band"
    cat "$out/speed-$1.txt"
}

emu=
daemon=
trap 'kill $emu $daemon 2>/dev/null' EXIT
. "${PMSM_START_SERVICE:-/payload/share/start-service.sh}"
start_drive_and_daemon
# Into control; a trip on the way (seen: lost-feedback on the guest's one CPU) is
# counted in start-trips.txt and cleared, at most four times.
trips=0
until ctl enable >/dev/null && ctl speed 1000 --wait --timeout 30 >"$out/speed-start.txt"; do
    trips=$((trips + 1))
    [ "$trips" -lt 5 ] || fail "no control after $trips trips at the start"
    ctl status --json >"$out/start-trip-$trips.json"
    sleep 0.2
    ctl clear || true
done
echo "$trips" >"$out/start-trips.txt"
cat "$out/speed-start.txt"

# a. The link down for a second, then up.
status a-before
event link-down
ip link set "$iface" down || fail "ip link set down"
i=0
while [ "$i" -lt 5 ]; do
    status "a-down-$i"
    alive "link down"
    sleep 0.2
    i=$((i + 1))
done
event link-up
ip link set "$iface" up || fail "ip link set up"
sleep 0.3
status a-up
alive "link up"
recover a
status a-after

# b. Foreign ids (the id map: 0x010-0x05F and 0x700-0x70F), then random ids.
event foreign-flood
cangen "$iface" -g 0 -I 123 -L 8 -D r -n 4000 -i &
g1=$!
cangen "$iface" -g 0 -I 6A5 -L r -D r -n 4000 -i &
g2=$!
cangen "$iface" -g 0 -I 7FF -L 8 -D i -n 4000 -i &
g3=$!
sleep 0.3
status b-foreign-during
wait $g1 $g2 $g3
event foreign-flood-end
sleep 0.2
status b-foreign-after
alive "foreign flood"
event random-flood
cangen "$iface" -g 0 -I r -L r -D r -i &
g4=$!
sleep 1
kill "$g4"
wait "$g4" 2>/dev/null
event random-flood-end
sleep 0.3
status b-random-after
alive "random flood"
state=$(sed -n 's/.*"state":"\([a-z-]*\)".*/\1/p' "$out/b-random-after.json")
if [ "$state" != running ]; then
    recover b
fi
status b-after

# c. Hand-made frames on the ids pmsmd reads (Feedback 0x021, LoadFeedback 0x041,
# DriveStatus 0x051, drive heartbeat 0x701) and on the drive's Command id 0x011.
event hand-made
for f in 021#0102 051#0C1A 701#05 041#00 011#0A05 \
    051#0C1A80000000BEEF 701#0500000000000000 041#0000000000001234 011#0A05000000000CE0; do
    cansend "$iface" "$f" || fail "cansend $f"
done
# A Feedback with a stale sequence (the live one goes on): rejected, or in conflict with
# the drive's own answer (code 21); never taken as the period's feedback silently.
cansend "$iface" 021#000000000000100F || fail "cansend stale Feedback"
event hand-made-end
sleep 0.3
status c-after
alive "hand-made frames"
state=$(sed -n 's/.*"state":"\([a-z-]*\)".*/\1/p' "$out/c-after.json")
if [ "$state" != running ]; then
    recover c
fi
status end

stop_service() {
    kill -TERM "$daemon"
    wait "$daemon"
    rc=$?
    [ "$rc" -eq 0 ] || fail "pmsmd exited $rc after SIGTERM ($1)"
    kill -INT "$emu" 2>/dev/null
    kill "$emu" 2>/dev/null
    wait "$emu" 2>/dev/null
}
stop_service c

# d. The drive's frames faulted at the source: a new drive and daemon, the drive with
# --inject; its files in d/.
out="$out/d"
mkdir -p "$out"
PMSM_EMU_ARGS="--inject drop=0.01,length=0.002,seed=7" start_drive_and_daemon
grep -q 'injecting frame faults drop=0.01,length=0.002,seed=7' "$out/emu.txt" ||
    fail "pmsm-emu did not say it injects"
trips=0
until ctl enable >/dev/null && ctl speed 1000 --wait --timeout 30 >"$out/speed-start.txt"; do
    trips=$((trips + 1))
    [ "$trips" -lt 5 ] || fail "d: no control after $trips trips under --inject"
    ctl status --json >"$out/start-trip-$trips.json"
    sleep 0.2
    ctl clear || true
done
echo "$trips" >"$out/start-trips.txt"
status d-before
sleep 1
status d-after
alive "injected faults"
stop_service d
echo "pmsmd-faults: DONE (cases checked on the host)"
