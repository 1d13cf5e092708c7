#!/bin/sh
# Guest test: the end-of-run hand-over over vcan between two processes against the
# forgery that looks exactly like the drive's end of the run, and pmsm-emu stopped by
# SIGTERM.
#
# 1. Forged acknowledgement of the run's own id. A third process reads each controller
#    "stopped" (0x700, state 4) off vcan0 and at once sends the drive's "stopped" (0x701)
#    with the same run id (counter 0, CRC-16 computed here as any node can): it reaches
#    pmsmctl while pmsm-emu still writes that run's trace file, before the drive's own
#    acknowledgement. The result must be right (pmsmctl waits for the run's own file:
#    the trace byte-identical to the in-process one) or the run must fail with the clear
#    error naming the run's missing file; never a wrong result with exit status 0.
#    Then SIGTERM ends that pmsm-emu between runs: exit 0, its final counts on stderr.
# 2. SIGTERM mid-run: pmsm-emu stopped after 3000 Commands of the first run exits 0 with
#    its final counts, the open run's file saved whole but marked ended=0; pmsmctl fails
#    with a clear error and writes no report.
# The candump log of the heartbeats (0x700..0x70F) goes to the host check
# (check-hil-vcan.sh), which counts the forgeries that came before the drive's own
# acknowledgement of their run.
set -u

out="${PMSM_VM_OUT:-/tmp/hil-vcan-own-stop}"
iface="${PMSM_VCAN:-vcan0}"
mkdir -p "$out"

fail() {
    echo "hil-vcan-own-stop: FAIL: $*"
    exit 1
}

# CRC-16/CCITT-FALSE over the arguments (hex bytes), printed as the frame carries it
# (little-endian).
crc16() {
    crc=65535
    for b in "$@"; do
        crc=$((crc ^ (0x$b << 8)))
        i=0
        while [ "$i" -lt 8 ]; do
            if [ $((crc & 32768)) -ne 0 ]; then
                crc=$((((crc << 1) ^ 4129) & 65535))
            else
                crc=$(((crc << 1) & 65535))
            fi
            i=$((i + 1))
        done
    done
    printf '%02X%02X' $((crc & 255)) $((crc >> 8))
}
[ "$(crc16 01 07 04 00 00 AD DE 00)" = EDA0 ] || fail "crc16 self-check"

# Reads candump -L lines of 0x700; for each "stopped" sends the drive's of the same id.
forger() {
    while read -r _ _ frame; do
        data=${frame#700#}
        case "$data" in
        04*)
            rid=${data#??????}
            rid=${rid%??????}
            lo=${rid%??}
            hi=${rid#??}
            forged="701#040000${lo}${hi}00$(crc16 01 07 04 00 00 "$lo" "$hi" 00)"
            cansend "$iface" "$forged" && echo "$forged" >>"$out/forged.txt"
            ;;
        esac
    done
}

# --- 1. the forged acknowledgement of each run's own id ---
candump -L "$iface,700:7F0" >"$out/heartbeats.log" 2>"$out/candump.err" &
dump=$!
fifo="/tmp/hil-vcan-own-stop.$$"
mkfifo "$fifo" || fail "mkfifo"
candump -L "$iface,700:7FF" >"$fifo" 2>/dev/null &
reader=$!
forger <"$fifo" &
forging=$!
mkdir -p "$out/runs"
pmsm-emu --bus "$iface" --mode lockstep --trace-dir "$out/runs" --trace "$out/emu-vcan.csv" \
    >"$out/emu.txt" 2>"$out/emu.err" &
emu=$!
trap 'kill $dump $reader $forging $emu 2>/dev/null; rm -f "$fifo"' EXIT
sleep 1

pmsmctl experiment paper --sweep nominal --bus "$iface" --emu-trace-dir "$out/runs" \
    --json "$out/vcan.json" >"$out/pmsmctl-vcan.txt" 2>"$out/pmsmctl-vcan.err"
vcan_status=$?
kill -TERM "$emu"
wait "$emu"
emu_status=$?
kill "$reader" "$forging" 2>/dev/null
[ -s "$out/forged.txt" ] || fail "the forger sent nothing"
echo "hil-vcan-own-stop: $(wc -l <"$out/forged.txt") forged drive 'stopped' of the runs' own ids"
cat "$out/emu.err"
[ "$emu_status" -eq 0 ] || fail "pmsm-emu exited $emu_status on SIGTERM"
grep -q 'pmsm-emu: stopped by SIGTERM: .* commands, .* frames sent' "$out/emu.err" ||
    fail "pmsm-emu printed no final counts on SIGTERM"
grep -q 'no run was open' "$out/emu.err" || fail "pmsm-emu had a run open after pmsmctl ended"

if [ "$vcan_status" -ne 0 ]; then
    cat "$out/pmsmctl-vcan.err"
    [ ! -e "$out/vcan.json" ] || fail "pmsmctl failed (exit $vcan_status) but wrote a report"
    clear=$(grep -m1 -E 'the trace of run [0-9]+ .* is not there|ended run|did not come within' \
        "$out/pmsmctl-vcan.err")
    [ -n "$clear" ] || fail "pmsmctl over $iface (exit $vcan_status) without the clear error"
    echo "failed-clearly: $clear" >"$out/verdict.txt"
else
    pmsmctl experiment paper --sweep nominal --bus sim --emu-trace "$out/emu-sim.csv" \
        >"$out/pmsmctl-sim.txt" 2>"$out/pmsmctl-sim.err" ||
        { cat "$out/pmsmctl-sim.err"; fail "pmsmctl --bus sim"; }
    rows=$(wc -l <"$out/emu-vcan.csv")
    [ "$rows" -gt 12000 ] || fail "the vcan trace has only $rows lines"
    cmp "$out/emu-vcan.csv" "$out/emu-sim.csv" ||
        fail "exit 0 but the vcan trace differs from the in-process one: a wrong result"
    runs=$(ls "$out/runs" | grep -c '^run-[0-9]*\.csv$')
    echo "right-result: $runs runs, $((rows - 1)) rows identical to the in-process trace" \
        >"$out/verdict.txt"
fi
cat "$out/verdict.txt"

# --- 2. SIGTERM mid-run ---
mkdir -p "$out/runs-term"
pmsm-emu --bus "$iface" --mode lockstep --trace-dir "$out/runs-term" \
    >"$out/emu-term.txt" 2>"$out/emu-term.err" &
emu=$!
sleep 1
pmsmctl experiment paper --sweep nominal --bus "$iface" --emu-trace-dir "$out/runs-term" \
    --json "$out/term.json" >"$out/pmsmctl-term.txt" 2>"$out/pmsmctl-term.err" &
ctl=$!
candump -n 3000 "$iface,011:7FF" >/dev/null 2>&1
kill -TERM "$emu"
wait "$emu"
emu_status=$?
wait "$ctl"
ctl_status=$?
cat "$out/emu-term.err"
[ "$emu_status" -eq 0 ] || fail "pmsm-emu stopped mid-run exited $emu_status"
grep -q 'pmsm-emu: stopped by SIGTERM: .*its trace saved marked incomplete (ended=0)' \
    "$out/emu-term.err" || fail "pmsm-emu did not report the open run saved incomplete"
file=$(ls "$out/runs-term" | grep '^run-[0-9]*\.csv$')
[ "$(echo "$file" | wc -w)" -eq 1 ] || fail "run files after the stop: $file"
head -n1 "$out/runs-term/$file" | grep -q ' ended=0$' ||
    fail "the open run's file is not marked incomplete: $(head -n1 "$out/runs-term/$file")"
tail -n1 "$out/runs-term/$file" | grep -q '^# end run_id=' ||
    fail "the open run's file has no end line: it was left half-written"
cat "$out/pmsmctl-term.err"
[ "$ctl_status" -ne 0 ] || fail "pmsmctl exited 0 although its drive stopped mid-run"
[ ! -e "$out/term.json" ] || fail "pmsmctl wrote a report of a run its drive stopped"
grep -q 'incomplete' "$out/pmsmctl-term.err" || fail "pmsmctl's error does not say incomplete"
echo "sigterm-mid-run: $(head -n1 "$out/runs-term/$file"); pmsmctl exit $ctl_status" \
    >>"$out/verdict.txt"
echo "hil-vcan-own-stop: PASS"
