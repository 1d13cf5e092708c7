#!/usr/bin/env python3
"""Decode a `candump -l` log with the project's DBC and summarise it.

Usage: decode_candump.py DBC LOG

Log lines look like `(1700000000.123456) vcan0 011#0D2A0000000000C4`.
Prints per message: frame count, nodes seen, sequence gaps, and min/max of
every signal. Exits 1 if any frame does not decode, has a bad CRC, a wrong
length or reserved bits set (or the log holds no frame), 2 on usage errors
or when cantools is missing.
"""

import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pmsm_can  # noqa: E402

LINE = re.compile(r"^\((?P<ts>[0-9.]+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]{3,8})#(?P<data>\S*)$")


class Summary:
    def __init__(self):
        self.count = 0
        self.nodes = set()
        self.ranges = {}
        self.last_sequence = {}
        self.sequence_gaps = 0

    def add(self, can_id, decoded):
        self.count += 1
        self.nodes.add(can_id & 0x0F)
        for name, value in decoded.items():
            lo, hi = self.ranges.get(name, (value, value))
            self.ranges[name] = (min(lo, value), max(hi, value))
        if "Sequence" in decoded:
            seq = int(decoded["Sequence"])
            last = self.last_sequence.get(can_id)
            if last is not None and seq != (last + 1) % 256:
                self.sequence_gaps += 1
            self.last_sequence[can_id] = seq


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    db = pmsm_can.load_dbc(argv[1])
    summaries = {}
    errors = []
    with open(argv[2]) as f:
        for number, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            m = LINE.match(line)
            if not m or m.group("data").startswith(("R", "#")):
                errors.append(f"line {number}: not a classical data frame: {line}")
                continue
            can_id = int(m.group("id"), 16)
            try:
                data = bytes.fromhex(m.group("data"))
            except ValueError:
                errors.append(f"line {number}: bad data bytes: {line}")
                continue
            if len(data) != 8:
                errors.append(f"line {number}: length {len(data)}, every frame has 8 bytes")
                continue
            message = pmsm_can.message_for_id(db, can_id)
            if message is None:
                errors.append(f"line {number}: unknown id {can_id:#05x}")
                continue
            try:
                decoded = message.decode(data, decode_choices=False, scaling=True)
            except Exception as e:
                errors.append(f"line {number}: {message.name} does not decode: {e}")
                continue
            problems = pmsm_can.integrity_problems(message, data, decoded, can_id)
            if problems:
                errors.extend(f"line {number}: {message.name}: {p}" for p in problems)
                continue
            summaries.setdefault(message.name, Summary()).add(can_id, decoded)
    for name in sorted(summaries):
        s = summaries[name]
        nodes = ",".join(str(n) for n in sorted(s.nodes))
        print(f"{name}: {s.count} frames, nodes {nodes}, sequence gaps {s.sequence_gaps}")
        for signal, (lo, hi) in s.ranges.items():
            print(f"  {signal}: {lo:g} .. {hi:g}")
    for e in errors[:50]:
        print(e)
    total = sum(s.count for s in summaries.values())
    print(f"decode_candump: {total} frames decoded, {len(errors)} bad")
    return 1 if errors or total == 0 else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
