#!/bin/sh
# The soak run (scripts/soak.sh): pmsm-emu free-running and `pmsmd --can` on one vcan for
# PMSM_SOAK_DURATION seconds (default 600) with a changing set-point and load and, between
# the changes, a randomly chosen injected fault: the link down for 50-500 ms (expected
# interface-down, 19), pmsm-emu stopped (SIGSTOP) for 5-50 ms (the drive's answers stop:
# lost-feedback, 1), a burst of forged DriveStatus frames with valid CRCs
# (hil/vm/forged-drive-status.log: dc-bus-implausible, 22). Each fault is waited for in
# status, then cleared (clear, enable, speed --wait). Telemetry is recorded throughout
# (`pmsmctl monitor --csv`, 50 windows a second); the events go to events.txt in loop
# periods. check-soak.sh judges it all. Random choices come from a seeded generator:
# PMSM_SOAK_SEED (default: from the clock), printed. With PMSM_SOAK_FRAME_FAULTS (a
# pmsm-emu --inject spec, e.g. drop=0.002,length=0.001,reorder=0.001; default: none), the
# drive's own frames meet random frame faults from the same seed all through the run:
# losses, frames of another length and reordered Feedbacks that the loop must reject or
# ride through, without a fault. With PMSM_SOAK_FLIGHT_DUMP=1, a flight-recorder dump of
# the first seconds goes to flight.csv.
# Runs under busybox sh in the VM (hil/vm/suite-soak.txt) or natively on a machine with
# vcan (scripts/soak.sh), with pmsm-emu, pmsmd, pmsmctl, canplayer on PATH.
set -u

out="${PMSM_VM_OUT:-/tmp/pmsm-soak}"
iface="${PMSM_VCAN:-vcan0}"
duration="${PMSM_SOAK_DURATION:-600}"
seed="${PMSM_SOAK_SEED:-$(($(date +%s) % 100000))}"
forged="${PMSM_SOAK_FORGED:-/payload/share/forged-drive-status.log}"
frame_faults="${PMSM_SOAK_FRAME_FAULTS:-}"
sock="/tmp/pmsm-soak-$$.sock"
mkdir -p "$out"
: >"$out/events.txt"
echo "soak: seed $seed, $duration s on $iface"
echo "seed $seed duration $duration" >"$out/run.txt"

fail() {
    echo "soak: FAIL: $*"
    [ -f "$out/pmsmd.log" ] && tail -n 20 "$out/pmsmd.log"
    dmesg >"$out/dmesg.txt" 2>&1
    exit 1
}
ctl() { pmsmctl --socket "$sock" "$@"; }
now_ms() { read -r up _ </proc/uptime && echo "${up%.*}${up#*.}0"; }
# The next pseudo-random number, 0..32767 (an LCG, so that a seed repeats a run).
rand() {
    seed=$(((seed * 1103515245 + 12345) % 2147483648))
    r=$((seed / 65536))
}
status() { ctl status --json >"$out/status.json" || fail "status"; }
field() { sed -n "s/.*\"$1\":\"\{0,1\}\([a-z0-9.-]*\).*/\1/p" "$out/status.json"; }
# The loop's period index (loop.period, first in "loop"): the index telemetry windows and
# fault records carry. It counts the periods an overrun skipped; loop.periods does not.
period_of() { sed -n 's/.*"loop":{"period":\([0-9]*\).*/\1/p' "$out/status.json"; }
periods() { status && period_of; }
# Periods skipped by overruns so far, from the last status.
missed() { sed -n 's/.*"missed_periods":\([0-9]*\).*/\1/p' "$out/status.json"; }
alive() {
    kill -0 "$daemon" 2>/dev/null || fail "pmsmd is gone"
    kill -0 "$emu" 2>/dev/null || fail "pmsm-emu is gone"
}
# The fault latched now (0: none), from the last status.
latched_code() { sed -n 's/.*"latched":{"code":\([0-9]*\).*/\1/p' "$out/status.json"; }
# Clears, enables and waits for $speed. A fault that comes during that wait is recorded as
# one nobody injected (with the stall the loop counted since the step began: check-soak.sh
# judges it), and the clear is tried again, three times at most.
recover() {
    attempt=0
    while :; do
        tries=0
        until ctl clear >/dev/null 2>&1 && ctl enable >/dev/null 2>&1; do
            tries=$((tries + 1))
            [ "$tries" -lt 50 ] || fail "clear + enable refused 50 times"
            sleep 0.1
        done
        ctl speed "$speed" --wait --timeout 30 >/dev/null && return
        attempt=$((attempt + 1))
        status
        cp "$out/status.json" "$out/unexpected-$step-recovery-$attempt.json"
        rcode=$(latched_code)
        echo "unexpected $p0 $(period_of) code=${rcode:-0} speed=$speed load=$load" \
            "stall=$(($(missed) - m0)) during=recovery" >>"$out/events.txt"
        [ "$attempt" -lt 3 ] || fail "speed $speed --wait after a clear failed 3 times"
    done
}

[ -r "$forged" ] || fail "no forged-frame log at $forged"
emu=
daemon=
monitor=
trap 'kill $emu $daemon $monitor 2>/dev/null' EXIT
. "${PMSM_START_SERVICE:-/payload/share/start-service.sh}"
if [ -n "$frame_faults" ]; then
    PMSM_EMU_ARGS="--inject $frame_faults,seed=$seed" start_drive_and_daemon
else
    start_drive_and_daemon
fi
speed=1000
load=0
trips=0
until ctl enable >/dev/null && ctl speed "$speed" --wait --timeout 30 >/dev/null; do
    trips=$((trips + 1))
    [ "$trips" -lt 5 ] || fail "no control after $trips trips at the start"
    sleep 0.2
    ctl clear || true
done
echo "start_trips $trips" >>"$out/run.txt"
echo "frame_faults ${frame_faults:-none}" >>"$out/run.txt"
# pmsmctl itself in the background (not the ctl function, whose subshell a SIGTERM would
# end while pmsmctl went on recording): SIGTERM ends the recording cleanly.
pmsmctl --socket "$sock" monitor --rate 50 --csv "$out/telemetry.csv" --lines >/dev/null \
    2>"$out/monitor.err" &
monitor=$!
sleep 0.5
if [ -n "${PMSM_SOAK_FLIGHT_DUMP:-}" ]; then
    # The flight recorder's last 2.4 s, 1.3 s into the profile: every period's sample, for
    # scripts/flight_speed_jumps.py (docs/testing.md, "Soak run").
    ( sleep 1.3; ctl dump "$out/flight.csv" --seconds 2.4 >"$out/flight.log" 2>&1 ) &
fi

end_ms=$(($(now_ms) + duration * 1000))
step=0
while [ "$(now_ms)" -lt "$end_ms" ]; do
    alive
    p0=$(periods)
    m0=$(missed)
    rand
    if [ $((step % 2)) -eq 0 ]; then
        # The profile: a set-point of 600..1400 rpm, a load of 0..2 N m ramped over 0.2 s.
        speed=$((600 + (r % 9) * 100))
        rand
        load="$((r % 5 / 2)).$((r % 2 * 5))"
        ctl load "$load" --rise 0.2 >/dev/null || fail "load $load"
        if ctl speed "$speed" --wait --timeout 30 >/dev/null; then
            sleep 0.4
            echo "profile $p0 $(periods) speed=$speed load=$load" >>"$out/events.txt"
        else
            # A fault nobody injected: recorded (check-soak.sh fails on it), cleared.
            status
            cp "$out/status.json" "$out/unexpected-$step.json"
            code=$(latched_code)
            # The periods overruns skipped in this step: a stall of the loop (check-soak.sh).
            stall=$(($(missed) - m0))
            recover
            echo "unexpected $p0 $(periods) code=${code:-0} speed=$speed load=$load stall=$stall" \
                >>"$out/events.txt"
        fi
    else
        kind=$((r % 3))
        rand
        t0=$(now_ms)
        case $kind in
        0)
            what=link-down expect=19 ms=$((50 + r % 451))
            ip link set "$iface" down || fail "ip link set down"
            sleep "$((ms / 1000)).$(printf %03d $((ms % 1000)))"
            ip link set "$iface" up || fail "ip link set up"
            ;;
        1)
            what=drive-stopped expect=1 ms=$((5 + r % 46))
            kill -STOP "$emu"
            sleep "0.$(printf %03d "$ms")"
            kill -CONT "$emu"
            ;;
        *)
            what=forged-drive-status expect=22 ms=0
            canplayer -t -I "$forged" "$iface=vcan0" || fail "canplayer"
            ;;
        esac
        tries=0
        state=
        while :; do
            status
            state=$(field state)
            [ "$state" = fault ] && break
            tries=$((tries + 1))
            [ "$tries" -lt 50 ] || break
            sleep 0.02
        done
        t1=$(now_ms)
        code=$(latched_code)
        at=$(sed -n 's/.*"latched":{[^}]*"period":\([0-9]*\).*/\1/p' "$out/status.json")
        cp "$out/status.json" "$out/fault-$step.json"
        stall=$(($(missed) - m0))
        if [ "$state" = fault ]; then
            recover
        fi
        t2=$(now_ms)
        echo "fault $p0 $(periods) kind=$what expect=$expect code=${code:-0} latched_at=${at:-0}" \
            "hold_ms=$ms detect_ms=$((t1 - t0)) recover_ms=$((t2 - t1)) state=$state stall=$stall" \
            >>"$out/events.txt"
    fi
    step=$((step + 1))
done

sleep 0.2
kill -TERM "$monitor"
wait "$monitor" || fail "the telemetry monitor exited with $?: $(cat "$out/monitor.err")"
monitor=
ctl status --json >"$out/end.json" || fail "status at the end"
kill -TERM "$daemon"
wait "$daemon"
rc=$?
[ "$rc" -eq 0 ] || fail "pmsmd exited $rc after SIGTERM"
kill "$emu" 2>/dev/null
wait "$emu" 2>/dev/null
# The guest kernel's log, for check-soak.sh to show beside a stall of the loop.
dmesg >"$out/dmesg.txt" 2>&1
cat "$out/monitor.err"
echo "soak: $step steps (checked by check-soak.sh)"
