#!/usr/bin/env bash
# Host check after the VM: what bad-frames.sh sent to pmsm-emu over vcan was counted and
# rejected, and only the fresh Commands inside the run were acted on.
# Usage: check-bad-frames.sh <guest output dir>
set -euo pipefail

root="${1:-${PMSM_VM_OUT:?output dir of the VM run}}"
dir="$root/bad-frames"
emu="$dir/emu.txt"
[[ -s "$emu" ]] || {
    echo "check-bad-frames: $emu missing or empty" >&2
    exit 1
}
fail() {
    echo "check-bad-frames: $*" >&2
    cat "$emu" >&2
    exit 1
}
rejected="$(grep '^pmsm-emu: rejected commands' "$emu")" || fail "no rejected-commands line"
[[ "$rejected" == *": 1 repeated, 1 stale sequence, 2 outside a run;"* ]] ||
    fail "expected 1 repeated, 1 stale, 2 outside a run: $rejected"
summary="$(grep '^pmsm-emu: [0-9]* commands' "$emu")" || fail "no summary line"
# 2 ignored before boot-up + 5 fresh + 2 rejected + 1 fresh after the flood decoded as
# Commands; the flood may add more only by passing the CRC-16 and 36 reserved bits.
commands=$(sed -E 's/^pmsm-emu: ([0-9]+) commands.*/\1/' <<<"$summary")
bad=$(sed -E 's/.* ([0-9]+) bad frames.*/\1/' <<<"$summary")
((commands == 10)) || fail "$commands Commands decoded, expected 10"
# The wrong length, the bad CRC, the reserved bit, and whatever the flood put on 0x011
# or on 0x700 and the LoadCommand id 0x031.
((bad >= 3)) || fail "$bad bad frames, expected at least 3"
# Acted on: the five fresh Commands before the flood and the one after it, nothing else
# (the flood itself is not recorded: its random ids include the Feedback id).
before=$(grep -c ' 021#' "$dir/feedbacks.log" || true)
after=$(grep -c ' 021#' "$dir/feedbacks-after.log" || true)
((before == 5 && after == 1)) ||
    fail "$before Feedbacks before the flood and $after after it, expected 5 and 1 (one per fresh Command)"
feedbacks=$((before + after))
echo "check-bad-frames: $commands Commands decoded, $feedbacks acted on, $bad bad frames, $rejected"
