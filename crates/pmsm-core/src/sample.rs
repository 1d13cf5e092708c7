//! What the drive measures once per period.

/// One sensor sample, taken at a period boundary `t_k`.
///
/// This is everything a controller gets from the drive: two phase currents
/// (the third follows from a floating neutral), the encoder angle and the
/// DC-bus voltage. Over the bus the values are fixed-point (see
/// [`crate::scaling`]); a plant with quantised sensors produces values that
/// are already on that grid.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSample {
    /// Phase-a current, A, positive into the motor.
    pub i_a_a: f64,
    /// Phase-b current, A, positive into the motor.
    pub i_b_a: f64,
    /// Mechanical rotor angle from the encoder, rad, in `[0, 2 pi)`.
    pub theta_m_rad: f64,
    /// DC-bus voltage, V.
    pub dc_bus_v: f64,
}

/// A sample as the wire carries it (the Feedback frame's fields): phase
/// currents in 1 mA counts and the 17-bit encoder count. A plant with
/// quantising sensors has these before it turns them into a
/// [`SensorSample`]; handing them on spares a second rounding that would
/// give them back bit for bit ([`crate::scaling`]'s round trips are exact
/// on the grid).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawSample {
    /// Phase-a current, raw (1 mA/LSB).
    pub i_a_raw: i16,
    /// Phase-b current, raw (1 mA/LSB).
    pub i_b_raw: i16,
    /// Encoder count, 0..2^17.
    pub angle_counts: u32,
}

impl RawSample {
    /// The wire's values of `sample` (the shared scalings).
    pub fn of(sample: &SensorSample) -> RawSample {
        use crate::scaling::{angle_to_counts, current_to_raw};
        RawSample {
            i_a_raw: current_to_raw(sample.i_a_a),
            i_b_raw: current_to_raw(sample.i_b_a),
            angle_counts: angle_to_counts(sample.theta_m_rad),
        }
    }
}
