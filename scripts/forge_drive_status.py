#!/usr/bin/env python3
"""Writes a canplayer log of forged DriveStatus frames for drive node 1 (id 0x051):
a DC bus of 100 V with the gates reported on, every sequence 0..255, valid CRC-16s.
The stale ones are rejected by the controller's frame check (stale_drive_status); the
first fresh one is a DC-bus jump no DC link makes (docs/faults.md code 22,
dc-bus-implausible). Used by hil/vm/soak.sh (the forged-frame burst):
    scripts/forge_drive_status.py > hil/vm/forged-drive-status.log
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pmsm_can import frame_crc  # noqa: E402

DRIVE_STATUS_ID = 0x051
DC_BUS_DV = 1000  # 100.0 V at 0.1 V/LSB

for seq in range(256):
    data = [DC_BUS_DV & 0xFF, DC_BUS_DV >> 8, 0x80, 0, 0, seq]
    crc = frame_crc(DRIVE_STATUS_ID, data)
    data += [crc & 0xFF, crc >> 8]
    print(f"(0.{seq:06d}) vcan0 {DRIVE_STATUS_ID:03X}#{bytes(data).hex().upper()}")
