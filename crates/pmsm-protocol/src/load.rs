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
//! | 5 | 1..=7 | instant within the period, 500 ns/LSB, 0..=99 ([`LoadInstant`]; 100..=127 refused) |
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

use crate::wire::{check_crc, get_i16, get_u16, put_i16, put_u16, seal};
use crate::DecodeError;

/// Where inside its period a LoadCommand acts: `raw * 500 ns` after the
/// period boundary the drive applies it at (docs/protocol.md, "When a
/// LoadCommand takes effect"). 7 bits, 0..=99: 100 steps of 500 ns cover
/// the 50 us period; 100..=127 would reach into the next period and are
/// refused by the decoder ([`DecodeError::OutOfRange`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub struct LoadInstant(u8);

impl LoadInstant {
    /// One LSB, ns.
    pub const LSB_NS: u32 = 500;
    /// Largest raw value: `99 * 500 ns = 49.5 us`, the last step inside the
    /// 50 us period.
    pub const MAX_RAW: u8 = 99;
    /// The period boundary itself.
    pub const BOUNDARY: LoadInstant = LoadInstant(0);

    /// The instant of a raw field value; `None` above [`Self::MAX_RAW`].
    pub const fn from_raw(raw: u8) -> Option<LoadInstant> {
        if raw <= Self::MAX_RAW {
            Some(LoadInstant(raw))
        } else {
            None
        }
    }

    /// The instant `ns` after the boundary, if the field carries it
    /// exactly: a multiple of 500 ns below 50 us. Anything else is `None`
    /// (never rounded: a load landing elsewhere than asked would be a
    /// silently different experiment).
    pub const fn from_ns(ns: u64) -> Option<LoadInstant> {
        if !ns.is_multiple_of(Self::LSB_NS as u64) {
            return None;
        }
        let raw = ns / Self::LSB_NS as u64;
        if raw <= Self::MAX_RAW as u64 {
            Some(LoadInstant(raw as u8))
        } else {
            None
        }
    }

    /// The raw field value, 0..=99.
    pub const fn raw(self) -> u8 {
        self.0
    }

    /// Time after the period boundary, ns.
    pub const fn ns(self) -> u32 {
        self.0 as u32 * Self::LSB_NS
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// LoadCommand: the torque target of the load stand, its rise time and
/// where inside the period it starts.
pub struct LoadCommand {
    /// Load torque target, raw (1 mN m/LSB).
    pub torque_target_raw: i16,
    /// Time to reach the target, ms (0 = a step).
    pub rise_time_ms: u16,
    /// Off (0 N m) when false.
    pub enable: bool,
    /// Rolling sequence number; LoadFeedback echoes the last accepted one.
    pub sequence: u8,
    /// Where after the period boundary the step (or the ramp's start)
    /// lands.
    pub instant: LoadInstant,
}

impl LoadCommand {
    /// A command from newtons-metres (quantised with the shared scaling),
    /// acting at the period boundary ([`LoadCommand::at_instant`] moves it
    /// inside the period).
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
            instant: LoadInstant::BOUNDARY,
        }
    }

    /// The same command acting at `instant` inside its period.
    pub const fn at_instant(self, instant: LoadInstant) -> LoadCommand {
        LoadCommand { instant, ..self }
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
        data[5] = self.enable as u8 | self.instant.raw() << 1;
        seal(id, &mut data);
        data
    }

    /// Decodes the 8 data bytes of the frame with id `id`: CRC, fields (an
    /// instant beyond the period is `OutOfRange`).
    pub fn from_bytes(id: u16, data: &[u8; 8]) -> Result<LoadCommand, DecodeError> {
        check_crc(id, data)?;
        let raw_instant = data[5] >> 1;
        let instant = LoadInstant::from_raw(raw_instant).ok_or(DecodeError::OutOfRange {
            field: "LoadCommand.instant",
            value: raw_instant,
        })?;
        Ok(LoadCommand {
            torque_target_raw: get_i16(data, 0),
            rise_time_ms: get_u16(data, 2),
            enable: data[5] & 1 != 0,
            sequence: data[4],
            instant,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_instant_field_spans_exactly_one_period() {
        let period_ns = (pmsm_core::SAMPLE_PERIOD_S * 1e9).round() as u64;
        assert_eq!(
            u64::from(LoadInstant::MAX_RAW as u32 + 1) * u64::from(LoadInstant::LSB_NS),
            period_ns
        );
        assert_eq!(LoadInstant::from_ns(period_ns), None);
        assert_eq!(
            LoadInstant::from_ns(period_ns - 500).map(LoadInstant::raw),
            Some(99)
        );
    }

    #[test]
    fn instants_off_the_grid_are_not_rounded() {
        assert_eq!(LoadInstant::from_ns(0), Some(LoadInstant::BOUNDARY));
        assert_eq!(
            LoadInstant::from_ns(18_500).map(LoadInstant::ns),
            Some(18_500)
        );
        assert_eq!(LoadInstant::from_ns(18_501), None);
        assert_eq!(LoadInstant::from_ns(250), None);
        assert_eq!(LoadInstant::from_ns(u64::MAX), None);
        assert_eq!(LoadInstant::from_raw(100), None);
    }

    #[test]
    fn the_instant_shares_byte_5_with_enable() {
        let id = 0x031;
        let cmd = LoadCommand::new(2.0, 0, true, 9).at_instant(LoadInstant::from_raw(99).unwrap());
        let data = cmd.to_bytes(id);
        assert_eq!(data[5], 1 | 99 << 1);
        assert_eq!(LoadCommand::from_bytes(id, &data), Ok(cmd));
    }
}
