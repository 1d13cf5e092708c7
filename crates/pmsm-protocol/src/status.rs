//! DriveStatus: drive -> controller, slow (e.g. every 20 ms).
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0..=1 | u16 LE | DC-bus voltage, 0.1 V/LSB |
//! | 2 | 0..=5 | fault bits (see [`FaultFlags`]) |
//! | 2 | 6 | reserved, 0 |
//! | 2 | 7 | state: 0 safe (gates off), 1 enabled |
//! | 3 | u8 | watchdog trips since start, modulo 256 |
//! | 4 | u8 | bad frames seen since start, modulo 256 |
//! | 5 | u8 | sequence, +1 per DriveStatus, wrapping |
//! | 6..=7 | u16 LE | CRC-16/CCITT-FALSE over the id and bytes 0..=5 |
//!
//! The counters wrap: a receiver counts the difference between two
//! consecutive statuses (at most 255 events between them).

use pmsm_core::scaling::{dc_bus_from_raw, dc_bus_to_raw};

use crate::wire::{check_crc, get_u16, put_u16, reserved_zero, seal};
use crate::DecodeError;

/// Fault bits of the drive. A bit stays set until the drive clears it (the
/// emulator documents when); Feedback's `fault` flag is "any latched bit
/// set" ([`FaultFlags::LATCHED`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FaultFlags(u8);

impl FaultFlags {
    /// A phase current beyond the drive's trip level.
    pub const OVER_CURRENT: FaultFlags = FaultFlags(1 << 0);
    /// No valid Command for the watchdog's number of periods: gates off.
    pub const WATCHDOG: FaultFlags = FaultFlags(1 << 1);
    /// A frame to this drive failed to decode (CRC, length, reserved bits).
    pub const BAD_FRAME: FaultFlags = FaultFlags(1 << 2);
    /// A Command arrived out of sequence.
    pub const SEQUENCE_GAP: FaultFlags = FaultFlags(1 << 3);
    /// DC-bus voltage outside the drive's window.
    pub const DC_BUS: FaultFlags = FaultFlags(1 << 4);
    /// The rotor speed beyond the drive's trip level.
    pub const OVER_SPEED: FaultFlags = FaultFlags(1 << 5);
    /// Every defined bit.
    pub const ALL: FaultFlags = FaultFlags(0x3F);
    /// The bits of faults that keep the gates off until cleared
    /// (over-current, watchdog, DC bus, over-speed; the others, bad frame
    /// and sequence gap, are events a DriveStatus reports once).
    /// Feedback's `fault` flag is "any of these set".
    pub const LATCHED: FaultFlags = FaultFlags(0x33);
    /// No bit.
    pub const NONE: FaultFlags = FaultFlags(0);

    /// `None` if a reserved bit is set.
    pub const fn from_bits(bits: u8) -> Option<FaultFlags> {
        if bits & !Self::ALL.0 == 0 {
            Some(FaultFlags(bits))
        } else {
            None
        }
    }

    /// The raw bits.
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Whether every bit of `other` is set.
    pub const fn contains(self, other: FaultFlags) -> bool {
        self.0 & other.0 == other.0
    }

    /// The latched-fault bits of the set ([`FaultFlags::LATCHED`]).
    pub const fn latched(self) -> FaultFlags {
        FaultFlags(self.0 & Self::LATCHED.0)
    }

    /// No bit set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The bits of both.
    pub const fn union(self, other: FaultFlags) -> FaultFlags {
        FaultFlags(self.0 | other.0)
    }

    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: FaultFlags) {
        self.0 |= other.0;
    }

    /// Clears the bits of `other`.
    pub fn remove(&mut self, other: FaultFlags) {
        self.0 &= !other.0;
    }
}

/// Bit of byte 2 that carries the state.
const STATE_SHIFT: u8 = 7;

/// What the inverter does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum DriveState {
    /// Gates off (pulse inhibit, no vector applied): disabled, or tripped.
    #[default]
    Safe = 0,
    /// Applying the commanded vectors.
    Enabled = 1,
}

impl DriveState {
    /// The state of a wire code, if it is one.
    pub const fn from_code(code: u8) -> Option<DriveState> {
        match code {
            0 => Some(DriveState::Safe),
            1 => Some(DriveState::Enabled),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// DriveStatus: the drive's bus voltage, faults, state and counters.
pub struct DriveStatus {
    /// DC-bus voltage, raw (0.1 V/LSB).
    pub dc_bus_raw: u16,
    /// Fault bits set.
    pub faults: FaultFlags,
    /// Gates off or following Commands.
    pub state: DriveState,
    /// Watchdog trips since start, modulo 256.
    pub watchdog_trips: u8,
    /// Frames to this drive that failed to decode, since start, modulo 256.
    pub bad_frames: u8,
    /// +1 per DriveStatus the drive sends, wrapping: a repeated or stale
    /// one is a duplicate or a replay.
    pub sequence: u8,
}

impl DriveStatus {
    /// DC-bus voltage, V.
    pub fn dc_bus_v(&self) -> f64 {
        dc_bus_from_raw(self.dc_bus_raw)
    }

    /// Set the DC bus from volts with the shared scaling.
    pub fn set_dc_bus_v(&mut self, dc_bus_v: f64) {
        self.dc_bus_raw = dc_bus_to_raw(dc_bus_v);
    }

    /// The 8 data bytes of the frame with id `id`, CRC included.
    pub fn to_bytes(&self, id: u16) -> [u8; 8] {
        let mut data = [0u8; 8];
        put_u16(&mut data, 0, self.dc_bus_raw);
        data[2] = self.faults.bits() | (self.state as u8) << STATE_SHIFT;
        data[3] = self.watchdog_trips;
        data[4] = self.bad_frames;
        data[5] = self.sequence;
        seal(id, &mut data);
        data
    }

    /// Decodes the 8 data bytes of the frame with id `id`: CRC, reserved
    /// bits, fields.
    pub fn from_bytes(id: u16, data: &[u8; 8]) -> Result<DriveStatus, DecodeError> {
        check_crc(id, data)?;
        let state_bit = 1u8 << STATE_SHIFT;
        reserved_zero(
            u32::from(data[2]),
            u32::from(!(FaultFlags::ALL.0 | state_bit)),
        )?;
        let faults =
            FaultFlags::from_bits(data[2] & !state_bit).ok_or(DecodeError::ReservedBitsSet)?;
        let state = if data[2] & state_bit != 0 {
            DriveState::Enabled
        } else {
            DriveState::Safe
        };
        Ok(DriveStatus {
            dc_bus_raw: get_u16(data, 0),
            faults,
            state,
            watchdog_trips: data[3],
            bad_frames: data[4],
            sequence: data[5],
        })
    }
}
