#!/bin/sh
# Guest test: the paper's scenario over real vcan between two processes (pmsm-emu in
# lockstep and pmsmctl's real-time loop) gives the very same true-state trace as the
# in-process bus (pmsmctl --bus sim, same emulator code in one process): the two trace
# files must be byte-identical. candump records the vcan traffic of that run for the host
# check (check-hil-vcan.sh decodes it with the DBC). Prints the lockstep throughput of both.
#
# During the vcan run a third process forges "stopped" heartbeats with cansend: the
# controller's (0x700) and the drive's (0x701), with run id 0xDEAD, in the first run (after
# its 2000th Command) and again later. They are not of the run going on: the drive counts
# and ignores them (cargo test -p pmsm-emu --test run_handshake checks the counts; stopped
# by SIGTERM at the end, the emulator prints them here), the loop too, and the result is the right
# one: the trace identical to the in-process one. Only if 0xDEAD happened to be the run's own id (1 in 65 535 a run)
# may the run fail instead, and then only with a clear error ("ended run", or the Feedback
# the drive no longer sends "did not come within the feedback timeout"). The verdict
# goes to $out/forgery.txt for check-hil-vcan.sh.
set -u

out="${PMSM_VM_OUT:-/tmp/hil-vcan}"
iface="${PMSM_VCAN:-vcan0}"
mkdir -p "$out"

fail() {
    echo "hil-vcan: FAIL: $*"
    exit 1
}

# An 8 MiB receive buffer (about 10 000 frames): under TCG candump shares two vCPUs with
# both sides of the run and, with the default buffer (about 250 frames), sometimes fell
# behind and lost frames (7 Commands and 4 Feedbacks of 48 000 in one CI run).
candump -L -r 8388608 "$iface" >"$out/hil-vcan.log" 2>"$out/candump.err" &
dump=$!
mkdir -p "$out/runs"
pmsm-emu --bus "$iface" --mode lockstep --trace-dir "$out/runs" --trace "$out/emu-vcan.csv" \
    >"$out/emu.txt" 2>&1 &
emu=$!

# The forger: "stopped" of run 0xDEAD in the controller's name and in the drive's
# (CRC-16 over id and payload, as any node on the bus can compute it).
forge() {
    cansend "$iface" 700#040000ADDE003EE7
    cansend "$iface" 701#040000ADDE00EDA0
    echo "forged at Command $1" >>"$out/forged.txt"
}
(
    candump -n 2000 "$iface,011:7FF" >/dev/null 2>&1 && forge 2000 &&
        candump -n 30000 "$iface,011:7FF" >/dev/null 2>&1 && forge 32000
) &
forger=$!
trap 'kill $dump $emu $forger 2>/dev/null' EXIT
sleep 1

# --sweep nominal: one load instant per controller (8 runs, not the full sweep's 64),
# so the suite under TCG takes the time it took before the sweep ran over the bus. The
# sub-period instants over the bus are checked on the host (hil_lockstep, pmsmctl's hil
# test); here the point is two processes over vcan.
pmsmctl experiment paper --sweep nominal --bus "$iface" --emu-trace-dir "$out/runs" \
    --json "$out/vcan.json" >"$out/pmsmctl-vcan.txt" 2>"$out/pmsmctl-vcan.err"
vcan_status=$?
kill "$emu" "$dump" "$forger" 2>/dev/null
wait "$emu" "$dump" 2>/dev/null
cat "$out/emu.txt"
[ -s "$out/forged.txt" ] || fail "the forger sent nothing during the run"
cat "$out/forged.txt"
if [ "$vcan_status" -ne 0 ]; then
    cat "$out/pmsmctl-vcan.err"
    # The drive that ended the run answers no further Command: the loop hears its
    # "stopped" ("ended run") or first misses the next Feedback and gives the run up.
    clear='ended run|did not come within the feedback timeout'
    if grep -q -E "$clear" "$out/pmsmctl-vcan.err"; then
        echo "failed-clearly: $(grep -m1 -E "$clear" "$out/pmsmctl-vcan.err")" >"$out/forgery.txt"
        echo "hil-vcan: the forged run id was the run's own: the run failed with the clear error"
        echo "hil-vcan: PASS"
        exit 0
    fi
    cat "$out/emu.txt"
    fail "pmsmctl over $iface (exit $vcan_status)"
fi
runs=$(ls "$out/runs" | grep -c '^run-[0-9]*\.csv$')
in_trace=$(cut -d, -f1 "$out/emu-vcan.csv" | sed 1d | uniq | wc -l)
[ "$runs" -ge 1 ] && [ "$runs" -eq "$in_trace" ] ||
    fail "$runs run files in the trace directory, $in_trace runs in the emulator's trace"
echo "hil-vcan: $runs run files in the trace directory, one per run"

pmsmctl experiment paper --sweep nominal --bus sim --emu-trace "$out/emu-sim.csv" \
    --json "$out/sim.json" >"$out/pmsmctl-sim.txt" 2>"$out/pmsmctl-sim.err" ||
    { cat "$out/pmsmctl-sim.err"; fail "pmsmctl --bus sim"; }

rows=$(wc -l <"$out/emu-vcan.csv")
[ "$rows" -gt 12000 ] || fail "the vcan trace has only $rows lines"
cmp "$out/emu-vcan.csv" "$out/emu-sim.csv" || fail "the vcan trace differs from the in-process one"
echo "hil-vcan: $((rows - 1)) trace rows identical over $iface and in process"
echo "right-result: $(wc -l <"$out/forged.txt") forgeries during the runs, $((rows - 1)) rows identical" \
    >"$out/forgery.txt"
echo "hil-vcan: lockstep over $iface (two processes):"
grep '^hil ' "$out/pmsmctl-vcan.txt"
echo "hil-vcan: lockstep in process (--bus sim):"
grep '^hil ' "$out/pmsmctl-sim.txt"
echo "hil-vcan: $(wc -l <"$out/hil-vcan.log") frames recorded by candump"
echo "hil-vcan: PASS"
