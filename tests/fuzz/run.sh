#!/usr/bin/env bash
# Runs the fuzz targets of tests/fuzz for a bounded time each (scripts/test.sh's `fuzz` step).
#
#   tests/fuzz/run.sh [--seconds N] [--grow] [TARGET...]     (no TARGET: every target)
#
# 1. installs cargo-fuzz (a pinned version, from crates.io) when `cargo fuzz` is missing;
# 2. checks that seeds/ is current and replays seeds/, corpus/ and regressions/ through the
#    targets' checks without libFuzzer (cargo test);
# 3. builds the targets (libFuzzer, coverage instrumentation, debug assertions on);
# 4. runs each target for N seconds from seeds/<target>, corpus/<target> and
#    regressions/<target>, printing "fuzz: <target>: E executions in S s, ok" or "CRASH";
#    the last line is "fuzz: P passed, F failed" (one per target).
# Fails if any target crashed, panicked, timed out on an input or ran out of memory; the input
# is kept in artifacts/<target>/ and the line to replay it is printed.
#
# New inputs go to a scratch directory, so a run leaves the repository as it was; with --grow
# they go into corpus/<target>, which is then minimised (cargo fuzz cmin, by a set cover of the
# edges reached: hit counts do not count, which keeps the corpus small) — commit the result.
#
# Environment: PMSM_FUZZ_SECONDS (per target, default 30), PMSM_FUZZ_SANITIZER (none, the
# default, or address: AddressSanitizer, built on the stable toolchain with RUSTC_BOOTSTRAP=1),
# PMSM_FUZZ_RSS_MB (memory limit per target, default 2048).
set -euo pipefail

fuzz_dir="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$fuzz_dir"
# Pinned so that a fresh machine installs what this script was written against, once.
cargo_fuzz_version=0.13.2
seconds="${PMSM_FUZZ_SECONDS:-30}"
sanitizer="${PMSM_FUZZ_SANITIZER:-none}"
rss_mb="${PMSM_FUZZ_RSS_MB:-2048}"
grow=0
targets=()
while (($# > 0)); do
    case "$1" in
    --seconds) seconds="$2"; shift 2 ;;
    --grow) grow=1; shift ;;
    -h | --help) sed -n '2,21p' "$0"; exit 0 ;;
    -*) echo "unknown option $1 (see --help)" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
    esac
done
[[ "$seconds" =~ ^[1-9][0-9]*$ ]] || { echo "--seconds / PMSM_FUZZ_SECONDS must be a whole number > 0, got '$seconds'" >&2; exit 2; }
case "$sanitizer" in
none) ;;
address) export RUSTC_BOOTSTRAP=1 ;; # -Zsanitizer on the stable toolchain
*) echo "PMSM_FUZZ_SANITIZER must be none or address, got '$sanitizer'" >&2; exit 2 ;;
esac
all_targets=()
while IFS= read -r t; do all_targets+=("$t"); done < <(sed -n 's/^name = "\([a-z_]*\)"$/\1/p' Cargo.toml | grep -v '^pmsm-fuzz$')
((${#targets[@]} > 0)) || targets=("${all_targets[@]}")
for t in "${targets[@]}"; do
    [[ " ${all_targets[*]} " == *" $t "* ]] || { echo "no fuzz target '$t' (targets: ${all_targets[*]})" >&2; exit 2; }
done

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "installing cargo-fuzz $cargo_fuzz_version (cargo install) ..."
    timeout 1200 cargo install cargo-fuzz --locked --version "$cargo_fuzz_version"
fi
echo "tools: $(cargo fuzz --version), sanitizer $sanitizer, $seconds s per target"

echo "=== seeds and corpus replayed without libFuzzer"
cargo test --locked --quiet

cargo_fuzz=(cargo fuzz)
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
echo "=== build"
if ! "${cargo_fuzz[@]}" build --fuzz-dir "$fuzz_dir" --sanitizer "$sanitizer" >"$scratch/build.log" 2>&1; then
    tail -n 40 "$scratch/build.log"
    echo "fuzz: the targets did not build"
    exit 1
fi
tail -n 1 "$scratch/build.log"
passed=0 failed=0 total_execs=0
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t" "artifacts/$t"
    if ((grow)); then out="corpus/$t"; else out="$scratch/$t"; mkdir -p "$out"; fi
    inputs=("$out")
    [[ "$out" == "corpus/$t" ]] || inputs+=("corpus/$t")
    for d in "seeds/$t" "regressions/$t"; do [[ -d "$d" ]] && inputs+=("$d"); done
    log="$scratch/$t.log"
    echo "=== $t: ${seconds} s from ${inputs[*]:1}"
    start=$SECONDS
    rc=0
    "${cargo_fuzz[@]}" run --fuzz-dir "$fuzz_dir" --sanitizer "$sanitizer" "$t" "${inputs[@]}" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb="$rss_mb" -print_final_stats=1 \
        -artifact_prefix="$fuzz_dir/artifacts/$t/" >"$log" 2>&1 || rc=$?
    took=$((SECONDS - start))
    execs="$(sed -n 's/^stat::number_of_executed_units: *\([0-9]*\)/\1/p' "$log" | tail -n1)"
    execs="${execs:-0}"
    total_execs=$((total_execs + execs))
    grep -E '^#[0-9]+[[:space:]]+(INITED|DONE)' "$log" || true
    if ((rc == 0)); then
        passed=$((passed + 1))
        echo "fuzz: $t: $execs executions in $took s, ok"
    else
        failed=$((failed + 1))
        # What libFuzzer said about the crash (the panic message and the input's file).
        grep -E -A 12 'panicked|ERROR: libFuzzer|deadly signal|==[0-9]+==ERROR' "$log" | head -n 40 || tail -n 40 "$log"
        artifact="$(sed -n 's/.*Test unit written to \(.*\)$/\1/p' "$log" | tail -n1)"
        echo "fuzz: $t: $execs executions in $took s, CRASH (exit $rc); input: ${artifact:-$fuzz_dir/artifacts/$t/}"
        [[ -z "$artifact" ]] || echo "  replay: cargo fuzz run --fuzz-dir tests/fuzz --sanitizer $sanitizer $t $artifact"
    fi
    if ((grow && rc == 0)); then
        echo "=== $t: minimising corpus/$t ($(find "corpus/$t" -type f | wc -l) files)"
        "${cargo_fuzz[@]}" cmin --fuzz-dir "$fuzz_dir" --sanitizer "$sanitizer" "$t" "corpus/$t" -- \
            -set_cover_merge=1 -use_counters=0 >"$scratch/$t.cmin.log" 2>&1 ||
            { tail -n 20 "$scratch/$t.cmin.log"; exit 1; }
        echo "corpus/$t: $(find "corpus/$t" -type f | wc -l) files"
    fi
done
echo "fuzz: $total_execs executions over ${#targets[@]} targets, ${seconds} s each"
echo "fuzz: $passed passed, $failed failed"
((failed == 0))
