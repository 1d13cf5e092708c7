//! LoadCommand (controller -> load stand) and LoadFeedback (stand ->
//! controller). The load stand shares its drive's node id.
//!
//! LoadCommand:
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0..=1 | i16 LE | load torque target, 1 mN m/LSB (positive opposes positive rotation) |
//! | 2..=3 | u16 LE | rise time to the target, ms (0: a step) |
//! | 4 | u8 | sequence |
//! | 5 | 0 | enable (0: the stand applies no torque) |
//! | 5 | 1..=7 | reserved, 0 |
//! | 6..=7 | u16 LE | CRC-16/CCITT-FALSE over the id and bytes 0..=5 |
//!
//! LoadFeedback:
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0..=1 | i16 LE | measured load torque, 1 mN m/LSB |
//! | 2..=3 | i16 LE | target being tracked, 1 mN m/LSB |
//! | 4 | u8 | state: 0 off, 1 ramping, 2 holding, 3 fault |
//! | 5 | u8 | sequence of the last LoadCommand accepted |
//! | 6..=7 | u16 LE | CRC-16/CCITT-FALSE over the id and bytes 0..=5 |

use pmsm_core::scaling::{torque_from_raw, torque_to_raw};

use crate::wire::{check_crc, get_i16, get_u16, put_i16, put_u16, reserved_zero, seal};
use crate::DecodeError;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// LoadCommand: the torque target of the load stand and its rise time.
pub struct LoadCommand {
    /// Load torque target, raw (1 mN m/LSB).
    pub torque_target_raw: i16,
    /// Time to reach the target, ms (0 = a step).
    pub rise_time_ms: u16,
    /// Off (0 N m) when false.
    pub enable: bool,
    /// Rolling sequence number; LoadFeedback echoes the last accepted one.
    pub sequence: u8,
}

impl LoadCommand {
    /// A command from newtons-metres (quantised with the shared scaling).
    pub fn new(
        torque_target_nm: f64,
        rise_time_ms: u16,
        enable: bool,
        sequence: u8,
    ) -> LoadCommand {
        LoadCommand {
            torque_target_raw: torque_to_raw(torque_target_nm),
            rise_time_ms,
            enable,
            sequence,
        }
    }

    /// The torque target, N m.
    pub fn torque_target_nm(&self) -> f64 {
        torque_from_raw(self.torque_target_raw)
    }

    /// The 8 data bytes of the frame with id `id`, CRC included.
    pub fn to_bytes(&self, id: u16) -> [u8; 8] {
        let mut data = [0u8; 8];
        put_i16(&mut data, 0, self.torque_target_raw);
        put_u16(&mut data, 2, self.rise_time_ms);
        data[4] = self.sequence;
        data[5] = self.enable as u8;
        seal(id, &mut data);
        data
    }

    /// Decodes the 8 data bytes of the frame with id `id`: CRC, reserved
    /// bits, fields.
    pub fn from_bytes(id: u16, data: &[u8; 8]) -> Result<LoadCommand, DecodeError> {
        check_crc(id, data)?;
        reserved_zero(u32::from(data[5]), 0xFE)?;
        Ok(LoadCommand {
            torque_target_raw: get_i16(data, 0),
            rise_time_ms: get_u16(data, 2),
            enable: data[5] & 1 != 0,
            sequence: data[4],
        })
    }
}

/// What the load stand is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum LoadState {
    /// No torque applied.
    #[default]
    Off = 0,
    /// Moving toward the target along the commanded rise.
    Ramping = 1,
    /// At the target.
    Holding = 2,
    /// The stand refused or lost the command; no torque applied.
    Fault = 3,
}

impl LoadState {
    /// The state of a wire code, if it is one.
    pub const fn from_code(code: u8) -> Option<LoadState> {
        match code {
            0 => Some(LoadState::Off),
            1 => Some(LoadState::Ramping),
            2 => Some(LoadState::Holding),
            3 => Some(LoadState::Fault),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// LoadFeedback: the stand's measured and target torque.
pub struct LoadFeedback {
    /// Measured load torque, raw (1 mN m/LSB).
    pub torque_measured_raw: i16,
    /// Target being tracked, raw (1 mN m/LSB).
    pub torque_target_raw: i16,
    /// What the stand is doing.
    pub state: LoadState,
    /// Sequence of the last LoadCommand accepted.
    pub sequence: u8,
}

impl LoadFeedback {
    /// Measured load torque, N m.
    pub fn torque_measured_nm(&self) -> f64 {
        torque_from_raw(self.torque_measured_raw)
    }

    /// The target being tracked, N m.
    pub fn torque_target_nm(&self) -> f64 {
        torque_from_raw(self.torque_target_raw)
    }

    /// The 8 data bytes of the frame with id `id`, CRC included.
    pub fn to_bytes(&self, id: u16) -> [u8; 8] {
        let mut data = [0u8; 8];
        put_i16(&mut data, 0, self.torque_measured_raw);
        put_i16(&mut data, 2, self.torque_target_raw);
        data[4] = self.state as u8;
        data[5] = self.sequence;
        seal(id, &mut data);
        data
    }

    /// Decodes the 8 data bytes of the frame with id `id`: CRC, fields.
    pub fn from_bytes(id: u16, data: &[u8; 8]) -> Result<LoadFeedback, DecodeError> {
        check_crc(id, data)?;
        let state = LoadState::from_code(data[4]).ok_or(DecodeError::OutOfRange {
            field: "LoadFeedback.state",
            value: data[4],
        })?;
        Ok(LoadFeedback {
            torque_measured_raw: get_i16(data, 0),
            torque_target_raw: get_i16(data, 2),
            state,
            sequence: data[5],
        })
    }
}
