#!/bin/sh
# Guest test: the paper's scenario over real vcan between two processes (pmsm-emu in
# lockstep and pmsmctl's real-time loop) gives the very same true-state trace as the
# in-process bus (pmsmctl --bus sim, same emulator code in one process): the two trace
# files must be byte-identical. candump records the vcan traffic of that run for the host
# check (check-hil-vcan.sh decodes it with the DBC). Prints the lockstep throughput of both.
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
pmsm-emu --bus "$iface" --mode lockstep --trace "$out/emu-vcan.csv" >"$out/emu.txt" 2>&1 &
emu=$!
trap 'kill $dump $emu 2>/dev/null' EXIT
sleep 1

# --sweep nominal: one load instant per controller (8 runs, not the full sweep's 64),
# so the suite under TCG takes the time it took before the sweep ran over the bus. The
# sub-period instants over the bus are checked on the host (hil_lockstep, pmsmctl's hil
# test); here the point is two processes over vcan.
pmsmctl experiment paper --sweep nominal --bus "$iface" --emu-trace "$out/emu-vcan.csv" \
    --json "$out/vcan.json" >"$out/pmsmctl-vcan.txt" 2>"$out/pmsmctl-vcan.err" ||
    { cat "$out/pmsmctl-vcan.err" "$out/emu.txt"; fail "pmsmctl over $iface"; }
kill "$emu" "$dump"
wait "$emu" "$dump" 2>/dev/null
cat "$out/emu.txt"

pmsmctl experiment paper --sweep nominal --bus sim --emu-trace "$out/emu-sim.csv" \
    --json "$out/sim.json" >"$out/pmsmctl-sim.txt" 2>"$out/pmsmctl-sim.err" ||
    { cat "$out/pmsmctl-sim.err"; fail "pmsmctl --bus sim"; }

rows=$(wc -l <"$out/emu-vcan.csv")
[ "$rows" -gt 12000 ] || fail "the vcan trace has only $rows lines"
cmp "$out/emu-vcan.csv" "$out/emu-sim.csv" || fail "the vcan trace differs from the in-process one"
echo "hil-vcan: $((rows - 1)) trace rows identical over $iface and in process"
echo "hil-vcan: lockstep over $iface (two processes):"
grep '^hil ' "$out/pmsmctl-vcan.txt"
echo "hil-vcan: lockstep in process (--bus sim):"
grep '^hil ' "$out/pmsmctl-sim.txt"
echo "hil-vcan: $(wc -l <"$out/hil-vcan.log") frames recorded by candump"
echo "hil-vcan: PASS"
