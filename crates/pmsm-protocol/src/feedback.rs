//! Feedback: drive -> controller, once per period, answering Command k with
//! the sample taken at t_k.
//!
//! | byte | bits | field |
//! |---|---|---|
//! | 0..=1 | i16 LE | i_a, 1 mA/LSB |
//! | 2..=3 | i16 LE | i_b, 1 mA/LSB |
//! | 4..=6 | 0..=16 of the 24-bit LE word | encoder angle, 17-bit counts |
//! | 4..=6 | 17..=19 | vector latched for the coming period (V0 when the gates are off) |
//! | 4..=6 | 20 | enabled (applying commanded vectors) |
//! | 4..=6 | 21 | fault (a latched fault of DriveStatus set: over-current, watchdog, DC bus) |
//! | 4..=6 | 22..=23 | reserved, 0 |
//! | 7 | u8 | sequence of the Command answered |
//!
//! No room for a CRC-16 (every bit carries the sample, quantised as the
//! offline run quantises it): the controller checks it against what it
//! sent instead: the sequence must be that of a Command it sent and not
//! answered yet, the latched vector that Command's (V0 when disabled),
//! the reserved bits 0, and one answer per period (docs/protocol.md).

use pmsm_core::scaling::{counts_to_angle_rad, current_from_raw, ENCODER_COUNTS_PER_REV};
use pmsm_core::{RawSample, SensorSample, VoltageVector};

use crate::wire::{get_i16, put_i16, reserved_zero};
use crate::DecodeError;

const ANGLE_MASK: u32 = ENCODER_COUNTS_PER_REV - 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
/// Feedback: the drive's sample at t_k, answering Command k.
pub struct Feedback {
    /// Phase-a current, raw (1 mA/LSB).
    pub i_a_raw: i16,
    /// Phase-b current, raw (1 mA/LSB).
    pub i_b_raw: i16,
    /// Encoder count, 0..2^17; encoding keeps it modulo one revolution.
    pub angle_counts: u32,
    /// The vector the drive latched for the coming period.
    pub latched_vector: VoltageVector,
    /// The drive follows Commands (enabled and not tripped).
    pub enabled: bool,
    /// A latched fault of DriveStatus is set ([`crate::FaultFlags::LATCHED`]).
    pub fault: bool,
    /// Sequence of the Command this answers.
    pub sequence: u8,
}

impl Feedback {
    /// Quantise a sample with the shared sensor scalings (the DC bus goes in
    /// DriveStatus, not here).
    pub fn from_sample(
        sample: &SensorSample,
        latched_vector: VoltageVector,
        enabled: bool,
        fault: bool,
        sequence: u8,
    ) -> Feedback {
        Feedback::from_raw(
            &RawSample::of(sample),
            latched_vector,
            enabled,
            fault,
            sequence,
        )
    }

    /// The same from the wire's values of a sample (a quantising plant's
    /// own, [`pmsm_core::RawSample`]).
    pub fn from_raw(
        raw: &RawSample,
        latched_vector: VoltageVector,
        enabled: bool,
        fault: bool,
        sequence: u8,
    ) -> Feedback {
        Feedback {
            i_a_raw: raw.i_a_raw,
            i_b_raw: raw.i_b_raw,
            angle_counts: raw.angle_counts,
            latched_vector,
            enabled,
            fault,
            sequence,
        }
    }

    /// The sample this frame carries; the DC bus comes from elsewhere
    /// (the last DriveStatus, or the nominal value).
    pub fn to_sample(&self, dc_bus_v: f64) -> SensorSample {
        SensorSample {
            i_a_a: self.i_a_a(),
            i_b_a: self.i_b_a(),
            theta_m_rad: self.theta_m_rad(),
            dc_bus_v,
        }
    }

    /// Phase-a current, A.
    pub fn i_a_a(&self) -> f64 {
        current_from_raw(self.i_a_raw)
    }

    /// Phase-b current, A.
    pub fn i_b_a(&self) -> f64 {
        current_from_raw(self.i_b_raw)
    }

    /// Mechanical rotor angle of the encoder count, rad.
    pub fn theta_m_rad(&self) -> f64 {
        counts_to_angle_rad(self.angle_counts)
    }

    /// The 8 data bytes.
    #[inline]
    pub fn to_bytes(&self) -> [u8; 8] {
        let mut data = [0u8; 8];
        put_i16(&mut data, 0, self.i_a_raw);
        put_i16(&mut data, 2, self.i_b_raw);
        let word = (self.angle_counts & ANGLE_MASK)
            | u32::from(self.latched_vector.index()) << 17
            | u32::from(self.enabled) << 20
            | u32::from(self.fault) << 21;
        data[4..7].copy_from_slice(&word.to_le_bytes()[..3]);
        data[7] = self.sequence;
        data
    }

    /// Decodes 8 data bytes: reserved bits, fields.
    #[inline]
    pub fn from_bytes(data: &[u8; 8]) -> Result<Feedback, DecodeError> {
        let word = u32::from_le_bytes([data[4], data[5], data[6], 0]);
        reserved_zero(word, 0b11 << 22)?;
        let index = ((word >> 17) & 0x07) as u8;
        let latched_vector =
            VoltageVector::from_index(index).ok_or(DecodeError::BadVector(index))?;
        Ok(Feedback {
            i_a_raw: get_i16(data, 0),
            i_b_raw: get_i16(data, 2),
            angle_counts: word & ANGLE_MASK,
            latched_vector,
            enabled: word & 1 << 20 != 0,
            fault: word & 1 << 21 != 0,
            sequence: data[7],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantised_sample_survives_bit_for_bit() {
        let sample = SensorSample {
            i_a_a: current_from_raw(-1234),
            i_b_a: current_from_raw(32767),
            theta_m_rad: counts_to_angle_rad(98_765),
            dc_bus_v: 311.0,
        };
        let fb = Feedback::from_sample(&sample, VoltageVector::V3, true, false, 9);
        let back = Feedback::from_bytes(&fb.to_bytes()).unwrap();
        assert_eq!(back.to_sample(311.0), sample);
    }
}
