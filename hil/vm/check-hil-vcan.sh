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
right-result:* | failed-clearly:*ended\ run*) ;;
*)
    echo "check-hil-vcan: verdict on the forged frames: $(cat "$verdict")" >&2
    exit 1
    ;;
esac
echo "check-hil-vcan: $(wc -w <<<"$forged") forged stopped heartbeats inside the runs; $(cat "$verdict")"
