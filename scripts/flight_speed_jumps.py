#!/usr/bin/env python3
"""The period-to-period change of the loop's speed estimate in a flight-recorder dump
(`pmsmctl dump`), in steady running: both periods running, the reference the same in
both and above --min-ref-rpm. Changes are scaled to 1000 rpm of reference. The periods
2000 n + 1 (those stepping on the Feedback of a period that sent the loop's heartbeat,
`heartbeat_every_periods` = 2000, in the two-sample pipeline) are shown apart from the
others: a sample instant that moves with the loop's work shows there first.

usage: scripts/flight_speed_jumps.py FLIGHT.csv [--every 2000] [--min-ref-rpm 500]
"""
import argparse
import csv
import sys


def number(text):
    try:
        return float(text)
    except ValueError:
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv")
    ap.add_argument("--every", type=int, default=2000, help="the heartbeat's period count")
    ap.add_argument("--min-ref-rpm", type=float, default=500.0)
    args = ap.parse_args()
    with open(args.csv, newline="") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    if not rows:
        sys.exit(f"{args.csv}: no samples")
    marked, others = [], []
    for a, b in zip(rows, rows[1:]):
        if a["state"] != "running" or b["state"] != "running":
            continue
        if int(b["period"]) != int(a["period"]) + 1:
            continue
        sa, sb = number(a["speed_rpm"]), number(b["speed_rpm"])
        ra, rb = number(a["speed_ref_rpm"]), number(b["speed_ref_rpm"])
        if None in (sa, sb, ra, rb) or ra != rb or rb < args.min_ref_rpm:
            continue
        change = (sb - sa) * 1000.0 / rb
        (marked if int(b["period"]) % args.every == 1 else others).append(change)
    if not others:
        sys.exit(f"{args.csv}: no steady running periods")
    mags = sorted(abs(x) for x in others)
    p99 = mags[min(len(mags) - 1, int(0.99 * len(mags)))]
    if marked:
        print(
            f"periods {args.every} n + 1: {len(marked)}, change per 1000 rpm "
            f"{min(marked):+.1f} .. {max(marked):+.1f} rpm"
        )
    else:
        print(f"periods {args.every} n + 1: none in steady running")
    print(
        f"other periods: {len(others)}, |change| per 1000 rpm: 99th percentile {p99:.1f} rpm, "
        f"max {mags[-1]:.1f} rpm, {sum(1 for m in mags if m > 10)} above 10 rpm"
    )


if __name__ == "__main__":
    main()
