#!/usr/bin/env bash
# Timing benchmark of the 20 kHz loop on this host (not a test: it asserts nothing).
#
#   scripts/bench-timing.sh [periods]        (default 100000 = 5 s at 20 kHz)
#
# 1. cyclictest -m -t1 -p80 -i50 -l <periods> -q: the kernel's wake-up latency floor here;
# 2. the pmsm-rt loop free-running at 20 kHz on the in-process bus against the emulated
#    drive, same number of periods (crates/pmsm-rt/benches/loop_timing.rs);
# 3. prints wake-up latency and period jitter percentiles (p50, p99, p99.9, max) side by
#    side, with the loop / cyclictest ratios (absolute microseconds differ run to run on a
#    shared machine; the ratio says what the loop adds to the kernel's floor);
# 4. lockstep throughput of the paper's scenario through the whole HIL path on the
#    in-process bus (pmsmctl experiment paper --bus sim): simulated s per wall-clock s.
# Needs root (or CAP_SYS_NICE) for SCHED_FIFO; without it both run, slower, and say so.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
periods="${1:-100000}"
[[ "$periods" =~ ^[1-9][0-9]*$ ]] || { echo "periods must be a positive integer" >&2; exit 2; }
# shellcheck source-path=SCRIPTDIR/..
# shellcheck source=hil/vm/deps.sh
. "$repo/hil/vm/deps.sh"
pmsm_ensure_apt rt-tests:cyclictest python3:python3

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

echo "== cyclictest -m -t1 -p80 -i50 -l $periods -q (histogram in us)"
cyclictest -m -t1 -p80 -i50 -l "$periods" -q -h 20000 >"$work/cyclictest.txt"

echo "== pmsm-rt loop, free-running, in-process bus, $periods periods"
(cd "$repo" && cargo bench -q -p pmsm-rt --bench loop_timing -- "$periods") | tee "$work/loop.txt"

echo "== lockstep throughput, paper scenario through the HIL path (in-process bus)"
(cd "$repo" && cargo run -q --release -p pmsmctl -- experiment paper --sweep nominal --bus sim 2>/dev/null) |
    grep '^hil ' | tee "$work/throughput.txt"

python3 - "$work/cyclictest.txt" "$work/loop.txt" <<'PY'
import sys

def cyclictest_percentiles(path):
    counts, overflow, max_us = {}, 0, None
    for line in open(path):
        line = line.strip()
        if line.startswith("# Histogram Overflows:"):
            overflow = int(line.split(":")[1].split()[0])
        elif line.startswith("# Max Latencies:"):
            max_us = int(line.split(":")[1].split()[0])
        elif line and not line.startswith("#"):
            us, n = line.split()[:2]
            counts[int(us)] = counts.get(int(us), 0) + int(n)
    total = sum(counts.values()) + overflow
    def q(p):
        rank, seen = p * total, 0
        for us in sorted(counts):
            seen += counts[us]
            if seen >= rank:
                return float(us)
        return float(max_us)
    return {"p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": float(max_us)}, total

def loop_line(path, name):
    for line in open(path):
        f = line.split()
        if f and f[0] == name:
            d = dict(zip(f[1::2], f[2::2]))
            return {k: float(d[k]) for k in ("p50", "p99", "p999", "max")}
    sys.exit(f"no {name} line in the loop's output")

cyc, n = cyclictest_percentiles(sys.argv[1])
wake = loop_line(sys.argv[2], "wake_latency_us")
jitter = loop_line(sys.argv[2], "period_jitter_us")
print()
print(f"{'us':<26}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>10}")
def row(name, d):
    print(f"{name:<26}" + "".join(f"{d[k]:>9.1f}" for k in ("p50", "p99", "p999")) + f"{d['max']:>10.1f}")
def ratio(name, d):
    r = {k: (d[k] / cyc[k] if cyc[k] > 0 else float("inf")) for k in d}
    print(f"{name:<26}" + "".join(f"{r[k]:>9.2f}" for k in ("p50", "p99", "p999")) + f"{r['max']:>10.2f}")
row(f"cyclictest latency ({n})", cyc)
row("loop wake-up latency", wake)
row("loop period jitter", jitter)
ratio("ratio wake / cyclictest", wake)
ratio("ratio jitter / cyclictest", jitter)
PY
