#!/usr/bin/env python3
"""Check docs/pmsm-hil.dbc against frames encoded by the Rust codec.

Usage: dbc_check.py DBC EXPECTED.json

EXPECTED.json is a list of {"id": int, "data": "hex of 8 bytes",
"signals": {name: physical value}}. For each entry cantools must decode the
bytes to exactly those signals (same names, values within 1e-9), encode the
values back to the same bytes, and the CRC and reserved bits must hold.
Exits 0 when every entry passes, 1 otherwise, 2 when cantools is missing.
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pmsm_can  # noqa: E402


def check_entry(db, entry):
    can_id = entry["id"]
    data = bytes.fromhex(entry["data"])
    expected = entry["signals"]
    message = pmsm_can.message_for_id(db, can_id)
    if message is None:
        return [f"no message in the DBC for id {can_id:#05x}"]
    try:
        decoded = message.decode(data, decode_choices=False, scaling=True)
    except Exception as e:  # cantools raises several types
        return [f"{message.name}: does not decode: {e}"]
    problems = pmsm_can.integrity_problems(message, data, decoded, can_id)
    if set(decoded) != set(expected):
        problems.append(
            f"{message.name}: signals differ: DBC has {sorted(decoded)}, codec has {sorted(expected)}"
        )
    for name, want in expected.items():
        got = decoded.get(name)
        if got is None or abs(got - want) > 1e-9 * max(1.0, abs(want)):
            problems.append(f"{message.name}.{name}: DBC decodes {got}, codec meant {want}")
    try:
        encoded = message.encode(expected, scaling=True, strict=True)
        if encoded != data:
            problems.append(
                f"{message.name}: cantools encodes {encoded.hex()}, codec sent {data.hex()}"
            )
    except Exception as e:
        problems.append(f"{message.name}: cantools cannot encode {expected}: {e}")
    return [f"id {can_id:#05x} data {data.hex()}: {p}" for p in problems]


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    db = pmsm_can.load_dbc(argv[1])
    with open(argv[2]) as f:
        entries = json.load(f)
    failures = []
    per_message = {}
    for entry in entries:
        message = pmsm_can.message_for_id(db, entry["id"])
        name = message.name if message else "?"
        per_message[name] = per_message.get(name, 0) + 1
        failures.extend(check_entry(db, entry))
    for line in failures[:50]:
        print(line)
    summary = ", ".join(f"{k} {v}" for k, v in sorted(per_message.items()))
    print(f"dbc_check: {len(entries)} frames ({summary}), {len(failures)} problems")
    return 1 if failures or not entries else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
