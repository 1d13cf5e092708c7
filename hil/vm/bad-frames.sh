#!/bin/sh
# Guest test: hand-made frames on the drive's ids reach pmsm-emu over vcan and none is
# acted on unless it is a valid, fresh Command inside a run. cansend sends, from a third
# process: Commands before the controller's boot-up (ignored), the boot-up heartbeat,
# five fresh Commands (acted on: five Feedbacks), a repeated and a stale sequence
# (rejected), a wrong length, a bad CRC-16, a reserved bit (bad frames); then a cangen
# flood of random ids, lengths and data. The frames carry CRC-16/CCITT-FALSE over id and
# bytes 0..5 (docs/protocol.md), precomputed with scripts/pmsm_can.py frame_crc.
# check-bad-frames.sh reads the counts on the host.
set -u

out="${PMSM_VM_OUT:-/tmp/bad-frames}"
iface="${PMSM_VCAN:-vcan0}"
mkdir -p "$out"

fail() {
    echo "bad-frames: FAIL: $*"
    exit 1
}

candump -L -r 8388608 "$iface,021:7FF" >"$out/feedbacks.log" 2>"$out/candump.err" &
dump=$!
# Lockstep: the watchdog counts Commands, not wall-clock time, so the gaps between
# cansend processes trip nothing (free-running, its trip would forget the phase).
pmsm-emu --bus "$iface" --mode lockstep --duration 10 >"$out/emu.txt" 2>&1 &
emu=$!
trap 'kill $dump $emu 2>/dev/null' EXIT
sleep 1

send() { cansend "$iface" "$1" || fail "cansend $1"; }

# Valid Commands (V2, enabled, sequences 0 and 1) before any boot-up: ignored.
send 011#0A00000000005BCD
send 011#0A01000000000A67
# The controller's boot-up heartbeat (node 0, counter 1) opens a run.
send 700#0001000000002B82
sleep 0.2
# Five fresh Commands, sequences 0..4: each acted on, each answered.
for f in 011#0A00000000005BCD 011#0A01000000000A67 011#0A0200000000D889 \
    011#0A03000000008923 011#0A04000000005D44; do
    send "$f"
done
# Sequence 4 again (repeated), sequence 2 (stale): valid CRC, rejected.
send 011#0A04000000005D44
send 011#0A0200000000D889
# A wrong length, a bad CRC-16 (sequence 5, last nibble changed), a reserved bit set
# (byte 3 bit 7, CRC right): bad frames, none acted on.
send 011#0A05
send 011#0A05000000000CE0
send 011#0A050080000056D5
# The drive's Feedbacks so far are counted apart: the flood's random ids hit the Feedback
# id 0x021 too (1 frame in 2048), and those are not the drive's.
sleep 0.3
kill "$dump"
wait "$dump" 2>/dev/null
# A flood of foreign frames: random ids, lengths and data, as fast as it goes.
cangen "$iface" -g 0 -I r -L r -D r -n 20000 || fail "cangen"
candump -L -r 8388608 "$iface,021:7FF" >"$out/feedbacks-after.log" 2>>"$out/candump.err" &
dump=$!
sleep 0.5
# The live stream goes on: sequence 5 is fresh and acted on.
send 011#0A05000000000CEE
sleep 0.5

# pmsm-emu ends by itself after --duration and prints its counts.
wait "$emu" || fail "pmsm-emu exited with $?"
kill "$dump"
wait "$dump" 2>/dev/null
cat "$out/emu.txt"
grep -q '^pmsm-emu: rejected commands' "$out/emu.txt" || fail "no summary from pmsm-emu"
echo "bad-frames: $(grep -c ' 021#' "$out/feedbacks.log") Feedbacks before the flood, $(grep -c ' 021#' "$out/feedbacks-after.log") after it"
echo "bad-frames: DONE (counts checked on the host)"
