"""Shared helpers of dbc_check.py and decode_candump.py: loading the DBC,
finding a frame's message under the node convention, the CRC-16 check."""

import sys

PIP_HINT = "cantools is missing: run `pip install cantools` (scripts/test.sh installs it)"


def import_cantools():
    try:
        import cantools  # noqa: F401
    except ImportError:
        print(PIP_HINT, file=sys.stderr)
        sys.exit(2)
    return cantools


def load_dbc(path):
    cantools = import_cantools()
    return cantools.database.load_file(path, strict=True)


def message_for_id(db, can_id):
    """The message of an id: an exact entry, else the node-1 layout of the
    same function (docs/protocol.md: node n uses id (id & 0x7F0) | n)."""
    for candidate in (can_id, (can_id & 0x7F0) | 1):
        try:
            return db.get_message_by_frame_id(candidate)
        except KeyError:
            continue
    return None


def crc8_sae_j1850(data):
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


assert crc8_sae_j1850(b"123456789") == 0x4B


def crc16_ccitt_false(data):
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, xorout 0."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


assert crc16_ccitt_false(b"123456789") == 0x29B1


def frame_crc(can_id, data):
    """The protocol's integrity field: CRC-16/CCITT-FALSE over the 11-bit id
    (two bytes, little-endian) and data bytes 0..5."""
    return crc16_ccitt_false(bytes([can_id & 0xFF, can_id >> 8]) + bytes(data[:6]))


def integrity_problems(message, data, decoded, can_id=None):
    """What is wrong with a decoded frame beyond decoding: DLC, CRC, reserved bits."""
    problems = []
    if len(data) != 8:
        problems.append(f"length {len(data)}, every frame has 8 bytes")
    if "Crc" in decoded and len(data) == 8:
        computed = frame_crc(message.frame_id if can_id is None else can_id, data)
        carried = data[6] | data[7] << 8
        if computed != carried:
            problems.append(f"bad CRC: computed {computed:#06x}, frame carries {carried:#06x}")
    for name, value in decoded.items():
        if name.startswith("Reserved") and value != 0:
            problems.append(f"reserved signal {name} = {value}")
    return problems
