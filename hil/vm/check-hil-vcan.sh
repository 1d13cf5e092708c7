#!/usr/bin/env bash
# Host check after the VM: the candump log of the HIL run over vcan decodes cleanly with
# the project's DBC (scripts/decode_candump.py: every frame decodes, CRCs and lengths
# right, no reserved bit set), and it holds the traffic of whole runs; the forged
# "stopped" heartbeats (run id 0xDEAD) are in it between Commands of a run, and the guest's
# verdict on them is the right result or the clear failure (hil-vcan.sh).
# Usage: check-hil-vcan.sh <guest output dir>
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
root="${1:-${PMSM_VM_OUT:?output dir of the VM run}}"
log="$root/hil-vcan/hil-vcan.log"
[[ -s "$log" ]] || {
    echo "check-hil-vcan: $log missing or empty: the guest recorded nothing" >&2
    exit 1
}
summary="$(python3 "$repo/scripts/decode_candump.py" "$repo/docs/pmsm-hil.dbc" "$log")" || {
    echo "$summary"
    echo "check-hil-vcan: the candump log does not decode cleanly" >&2
    exit 1
}
echo "$summary"
commands=$(grep -c ' 011#' "$log")
feedbacks=$(grep -c ' 021#' "$log")
# A run is 12 000 periods: one Command and one Feedback each.
((commands >= 12000 && commands == feedbacks)) || {
    echo "check-hil-vcan: $commands Commands, $feedbacks Feedbacks: not whole runs" >&2
    exit 1
}
echo "check-hil-vcan: $commands Commands and as many Feedbacks decoded with the DBC"

# The forged frames went out while a run was going on: a Command before and after each.
first=$(grep -n -m1 ' 011#' "$log" | cut -d: -f1)
last=$(grep -n ' 011#' "$log" | tail -n1 | cut -d: -f1)
forged=$(grep -n -E ' 70[01]#040000ADDE00' "$log" | cut -d: -f1 || true)
[[ -n "$forged" ]] || {
    echo "check-hil-vcan: no forged stopped heartbeat in the log" >&2
    exit 1
}
for line in $forged; do
    ((first < line && line < last)) || {
        echo "check-hil-vcan: a forged frame at line $line is outside the runs ($first..$last)" >&2
        exit 1
    }
done
verdict="$root/hil-vcan/forgery.txt"
[[ -s "$verdict" ]] || {
    echo "check-hil-vcan: the guest left no verdict on the forged frames ($verdict)" >&2
    exit 1
}
case "$(cat "$verdict")" in
right-result:* | failed-clearly:*ended\ run* | failed-clearly:*did\ not\ come\ within*) ;;
*)
    echo "check-hil-vcan: verdict on the forged frames: $(cat "$verdict")" >&2
    exit 1
    ;;
esac
echo "check-hil-vcan: $(wc -w <<<"$forged") forged stopped heartbeats inside the runs; $(cat "$verdict")"

# The drive's "stopped" forged with each run's own id (hil-vcan-own-stop.sh): valid frames
# (they decode with the DBC, CRC right), at least one of them on the bus before the
# drive's own acknowledgement of its run (counter not 0), and the guest's verdict the right
# result or the clear failure; then pmsm-emu stopped by SIGTERM mid-run left the open
# run's file marked ended=0.
own="$root/hil-vcan-own-stop"
heartbeats="$own/heartbeats.log"
[[ -s "$heartbeats" ]] || {
    echo "check-hil-vcan: $heartbeats missing or empty" >&2
    exit 1
}
python3 "$repo/scripts/decode_candump.py" "$repo/docs/pmsm-hil.dbc" "$heartbeats" >/dev/null || {
    echo "check-hil-vcan: the heartbeats of the own-id forgery do not decode cleanly" >&2
    exit 1
}
read -r forged ahead < <(awk '
    { n = split($3, f, "#"); id = f[1]; d = f[2] }
    id == "701" && substr(d, 1, 2) == "04" {
        run = substr(d, 7, 4)
        if (substr(d, 3, 4) == "0000") { forged++; if (!(run in acked)) ahead++ }
        else acked[run] = 1
    }
    END { print forged + 0, ahead + 0 }' "$heartbeats")
((forged >= 1 && ahead >= 1)) || {
    echo "check-hil-vcan: $forged forged own-id stopped, $ahead before the drive's own" >&2
    exit 1
}
verdict="$own/verdict.txt"
[[ -s "$verdict" ]] || {
    echo "check-hil-vcan: the guest left no verdict on the own-id forgery ($verdict)" >&2
    exit 1
}
case "$(head -n1 "$verdict")" in
right-result:* | failed-clearly:*is\ not\ there* | failed-clearly:*ended\ run* | \
    failed-clearly:*did\ not\ come\ within*) ;;
*)
    echo "check-hil-vcan: verdict on the own-id forgery: $(head -n1 "$verdict")" >&2
    exit 1
    ;;
esac
grep -q '^sigterm-mid-run: # pmsm-emu run_id=.* ended=0; pmsmctl exit [1-9]' "$verdict" || {
    echo "check-hil-vcan: no verdict of the SIGTERM mid-run case in $verdict" >&2
    exit 1
}
echo "check-hil-vcan: $forged drive stopped forged with the run's own id, $ahead before the" \
    "drive's own acknowledgement; $(head -n1 "$verdict")"
echo "check-hil-vcan: $(grep '^sigterm-mid-run' "$verdict")"
