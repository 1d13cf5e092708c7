#!/usr/bin/env bash
# The whole test run, the same on a developer's machine and in CI (.ci/run):
#   1. installs what the tests need when it is missing (apt: qemu-system-x86, busybox-static,
#      can-utils, rt-tests, xz-utils, fonts-dejavu-core; pip: cantools; rustup: rustfmt, clippy);
#   2. cargo fmt --all -- --check
#   3. cargo clippy --workspace --all-targets --all-features -- -D warnings (the vcan-gated VM tests too)
#   4. cargo test --workspace            (host tests)
#   5. tests/fuzz/run.sh                 (each fuzz target for PMSM_FUZZ_SECONDS, default 30;
#                                         installs cargo-fuzz when missing)
#   6. scripts/vcan-vm.sh                (vcan tests in qemu VMs: hil/vm/suite.txt, suite-icount.txt)
#   7. scripts/soak.sh                   (a short soak: PMSM_SOAK_SECONDS, default 5, of guest time
#                                         with faults injected from seed PMSM_SOAK_SEED, default 1)
# "scripts/test.sh vm clippy" runs only those steps (always in the order above).
# Stops at the first failing step, says which, and prints a summary with the time of each step
# and the lines "host: N passed, M failed", "fuzz: N passed, M failed" (targets) and
# "vm: N passed, M failed", and the soak's verdict line.
#
# Environment: PMSM_STEP_TIMEOUT (seconds per step, default 1800); the PMSM_VM_* variables
# of scripts/vcan-vm.sh; the PMSM_FUZZ_* variables of tests/fuzz/run.sh.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
# shellcheck source-path=SCRIPTDIR/..
# shellcheck source=hil/vm/deps.sh
. hil/vm/deps.sh

step_timeout="${PMSM_STEP_TIMEOUT:-1800}"
logs="$(mktemp -d)"
trap 'rm -rf "$logs"' EXIT
run_start=$SECONDS
summary=()
counts=()

finish() { # <status line>
    echo
    echo "=== test.sh summary"
    printf '  %s\n' "${summary[@]}"
    ((${#counts[@]} == 0)) || printf '%s\n' "${counts[@]}"
    echo "$1"
}

# Runs one step with a timeout, its output shown and kept in $logs/<name>.log.
step() { # <name> <command...>
    local name="$1" start rc=0
    shift
    echo
    echo "=== test.sh: $name: $*"
    start=$SECONDS
    local runner=(timeout -k 30 "$step_timeout")
    # Shell functions cannot run under timeout(1); they bound their own commands.
    if declare -F "$1" >/dev/null; then runner=(); fi
    set +e
    # The VM's "vm: N passed, M failed" and the fuzzers' "fuzz: ..." are shown once, in the
    # summary, so that a reader summing such lines counts each test once.
    "${runner[@]}" "$@" 2>&1 | tee "$logs/$name.log" |
        { grep --line-buffered -v -E '^vm: |^fuzz: [0-9]+ passed' || true; }
    rc=${PIPESTATUS[0]}
    set -e
    local took=$((SECONDS - start))
    if ((rc == 0)); then
        summary+=("$(printf 'ok    %-8s %4ds' "$name" "$took")")
        return 0
    fi
    local why="exit $rc"
    ((rc != 124)) || why="timed out after ${step_timeout}s"
    summary+=("$(printf 'FAIL  %-8s %4ds  (%s)' "$name" "$took" "$why")")
    collect_counts
    finish "test.sh: FAILED at step '$name' ($why); see its output above"
    exit 1
}

# Sums cargo's "test result:" lines and repeats the VM's count line.
collect_counts() {
    counts=()
    if [[ -f "$logs/test.log" ]]; then
        counts+=("$(awk '/^test result:/ {
                for (i = 1; i <= NF; i++) {
                    if ($(i + 1) ~ /^passed;/) p += $i
                    if ($(i + 1) ~ /^failed;/) f += $i
                }
            } END { printf "host: %d passed, %d failed", p, f }' "$logs/test.log")")
    fi
    if [[ -f "$logs/fuzz.log" ]] && grep -q -E '^fuzz: [0-9]+ passed' "$logs/fuzz.log"; then
        counts+=("$(grep -E '^fuzz: [0-9]+ passed' "$logs/fuzz.log" | tail -n1)")
    fi
    if [[ -f "$logs/vm.log" ]] && grep -q '^vm: ' "$logs/vm.log"; then
        counts+=("$(grep '^vm: ' "$logs/vm.log" | tail -n1)")
    fi
    if [[ -f "$logs/soak.log" ]] && grep -q -E '^soak: (PASS|FAIL)' "$logs/soak.log"; then
        counts+=("$(grep -E '^soak: (PASS|FAIL)' "$logs/soak.log" | tail -n1)")
    fi
}

install_tools() {
    pmsm_ensure_apt qemu-system-x86:qemu-system-x86_64 busybox-static:/bin/busybox \
        can-utils:candump rt-tests:cyclictest xz-utils:xz \
        fonts-dejavu-core:/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf python3:python3
    if ! python3 -c 'import cantools' 2>/dev/null; then
        python3 -m pip --version >/dev/null 2>&1 || pmsm_ensure_apt python3-pip:/usr/lib/python3/dist-packages/pip/__init__.py
        echo "installing cantools (pip) ..."
        python3 -m pip install --quiet --disable-pip-version-check --timeout 60 cantools 2>/dev/null ||
            python3 -m pip install --quiet --disable-pip-version-check --timeout 60 --break-system-packages cantools
    fi
    if command -v rustup >/dev/null; then
        cargo fmt --version >/dev/null 2>&1 || rustup component add rustfmt
        cargo clippy --version >/dev/null 2>&1 || rustup component add clippy
    fi
    echo "tools: $(qemu-system-x86_64 --version | head -n1); $(cargo --version); cantools $(python3 -c 'import cantools; print(cantools.__version__)')"
}

wanted=" ${*:-tools fmt clippy test fuzz vm soak} "
for arg in "$@"; do
    [[ " tools fmt clippy test fuzz vm soak " == *" $arg "* ]] || {
        echo "usage: scripts/test.sh [tools|fmt|clippy|test|fuzz|vm|soak]...  (no argument: all, in this order)" >&2
        exit 2
    }
done
selected() { [[ "$wanted" == *" $1 "* ]]; }

selected tools && step tools install_tools
selected fmt && step fmt cargo fmt --all -- --check
selected clippy && step clippy cargo clippy --workspace --all-targets --all-features -- -D warnings
selected test && step test cargo test --workspace --no-fail-fast
selected fuzz && step fuzz tests/fuzz/run.sh
selected vm && step vm scripts/vcan-vm.sh
selected soak && step soak scripts/soak.sh --duration "${PMSM_SOAK_SECONDS:-5}" --seed "${PMSM_SOAK_SEED:-1}"
collect_counts
took=$((SECONDS - run_start))
finish "test.sh: all selected steps passed in $((took / 60))m$((took % 60))s"
