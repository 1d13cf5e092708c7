#!/usr/bin/env bash
# The soak run: pmsmd and the emulated drive free-running over vcan for --duration seconds
# (default 600) with a changing set-point and load and randomly injected faults
# (hil/vm/soak.sh), then judged by hil/vm/check-soak.sh. The last line is the verdict,
# `soak: PASS|FAIL ...`; the exit status matches it.
#
#   scripts/soak.sh [--duration SECONDS] [--seed N] [--vm|--native]
#
# Where it runs: natively when the interface PMSM_VCAN (default vcan0) exists and is a vcan
# (needs root: the run takes the link down and up); otherwise inside the vcan VM harness
# (hil/vm/suite-soak.txt: one vCPU on the guest's instruction clock, about ten times
# slower than real time on the host; the harness's PMSM_VM_* variables apply, e.g.
# PMSM_VM_ICOUNT= PMSM_VM_CPUS=2 for the host's clock).
set -euo pipefail
cd "$(dirname "$0")/.."

duration=600
seed=""
where=auto
while [[ $# -gt 0 ]]; do
    case "$1" in
    --duration)
        [[ $# -ge 2 && "$2" =~ ^[1-9][0-9]*$ ]] || { echo "soak: --duration needs whole seconds > 0" >&2; exit 2; }
        duration="$2"
        shift 2
        ;;
    --seed)
        [[ $# -ge 2 && "$2" =~ ^[0-9]+$ ]] || { echo "soak: --seed needs a whole number" >&2; exit 2; }
        seed="$2"
        shift 2
        ;;
    --vm) where=vm; shift ;;
    --native) where=native; shift ;;
    -h | --help)
        sed -n '2,13p' "$0"
        exit 0
        ;;
    *)
        echo "soak: unknown argument '$1' (usage: scripts/soak.sh [--duration SECONDS] [--seed N] [--vm|--native])" >&2
        exit 2
        ;;
    esac
done
[[ -n "$seed" ]] || seed=$((RANDOM * 3 + $(date +%s) % 3))

iface="${PMSM_VCAN:-vcan0}"
if [[ "$where" == auto ]]; then
    if ip -details link show "$iface" 2>/dev/null | grep -qw vcan; then
        where=native
    else
        where=vm
    fi
fi
echo "soak: $duration s, seed $seed, $where"

if [[ "$where" == native ]]; then
    out="${PMSM_SOAK_OUT:-target/soak}"
    rm -rf "$out"
    mkdir -p "$out"
    cargo build --release -p pmsm-emu -p pmsmd -p pmsmctl
    set +e
    PATH="$PWD/target/release:$PATH" PMSM_VM_OUT="$out" PMSM_VCAN="$iface" \
        PMSM_SOAK_DURATION="$duration" PMSM_SOAK_SEED="$seed" \
        PMSM_SOAK_FORGED="$PWD/hil/vm/forged-drive-status.log" \
            PMSM_START_SERVICE="$PWD/hil/vm/start-service.sh" sh hil/vm/soak.sh
    run=$?
    hil/vm/check-soak.sh "$out" | tee "$out/verdict.txt"
    check=${PIPESTATUS[0]}
    set -e
    [[ $run -eq 0 && $check -eq 0 ]] || {
        [[ $run -eq 0 ]] || echo "soak: FAIL: the run itself failed (exit $run)"
        exit 1
    }
    exit 0
fi

# In the VM: guest seconds plus start-up, and about ten host seconds per guest second.
log="$(mktemp /tmp/pmsm-soak.XXXXXX.log)"
set +e
PMSM_VM_SUITE=hil/vm/suite-soak.txt \
    PMSM_GUEST_PMSM_SOAK_DURATION="$duration" PMSM_GUEST_PMSM_SOAK_SEED="$seed" \
    PMSM_VM_TEST_TIMEOUT="${PMSM_VM_TEST_TIMEOUT:-$((duration + 300))}" \
    PMSM_VM_TIMEOUT="${PMSM_VM_TIMEOUT:-$((duration * 15 + 600))}" \
    scripts/vcan-vm.sh 2>&1 | tee "$log"
vm=${PIPESTATUS[0]}
set -e
verdict="$(grep -E '^soak: (PASS|FAIL) ' "$log" | tail -n1 || true)"
if [[ -z "$verdict" ]]; then
    echo "soak: FAIL seed $seed, $duration s: no verdict (the VM run ended with exit $vm; its log: $log)"
    exit 1
fi
if [[ $vm -ne 0 && "$verdict" == "soak: PASS"* ]]; then
    echo "soak: FAIL seed $seed, $duration s: the checks passed but the VM run failed (exit $vm; log: $log)"
    exit 1
fi
echo "$verdict"
[[ "$verdict" == "soak: PASS"* ]]
