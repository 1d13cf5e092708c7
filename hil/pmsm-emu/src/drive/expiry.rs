//! Free-running vector expiry: a Command's vector is good for one PWM
//! period (plus a tolerance for a late SYNC). A drive that hears nothing
//! new applies the zero vector rather than holding an active one, which on
//! a DTC drive would drive a DC current through the winding until the
//! watchdog; after its zero-vector grace (none by default: at speed V0
//! brakes, docs/protocol.md) it blocks its gates.

use pmsm_core::{VoltageVector, SAMPLE_PERIOD_S};
use pmsm_plant::{InverterCommand, Plant, PlantError};

/// Free-running: how long a Command's vector acts without a newer Command,
/// by default, in periods (one period plus 25 % for a late SYNC); then V0.
pub const VECTOR_LIFETIME_PERIODS: f64 = 1.25;
/// Free-running: how long the drive applies V0 after a vector expired, by
/// default, in periods; then the gates go off. None: at speed V0 brakes
/// while the gates off let the motor coast, and the controller restarts
/// its flux observer after a gap either way (docs/protocol.md has the
/// measurements behind the choice).
pub const ZERO_VECTOR_GRACE_PERIODS: f64 = 0.0;

/// Shortest gates-off stage the plant clock (1 ps) can tell from none.
const PLANT_CLOCK_RESOLUTION_S: f64 = 1e-12;

/// The expiry stages of a latched vector: the vector for `lifetime_s`,
/// V0 for up to `grace_s`, then the gates off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct VectorExpiry {
    lifetime_s: f64,
    grace_s: f64,
}

/// Which stages an advance went through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Expiry {
    /// The latched command acted throughout (no vector, or a newer
    /// Command within the lifetime).
    None,
    /// The vector expired to V0, and V0 acted to the end.
    ZeroVector,
    /// The vector expired, V0 acted for its grace, then the gates went off.
    GatesOff,
}

impl VectorExpiry {
    /// Stages of `lifetime_periods` and `grace_periods` control periods.
    pub(crate) fn from_periods(lifetime_periods: f64, grace_periods: f64) -> VectorExpiry {
        VectorExpiry {
            lifetime_s: lifetime_periods * SAMPLE_PERIOD_S,
            grace_s: grace_periods * SAMPLE_PERIOD_S,
        }
    }

    /// Advances `plant` by `dt_s` with its latched command and that
    /// command's expiry stages, then latches `next`. A plant refusal ends
    /// the advance where it happened.
    pub(crate) fn advance(
        &self,
        plant: &mut Plant,
        dt_s: f64,
        next: InverterCommand,
    ) -> Result<Expiry, PlantError> {
        let lifetime_s = self.lifetime_s;
        if plant.latched_command().is_gates_off() || dt_s <= lifetime_s {
            plant.try_advance_inverter(dt_s, next)?;
            return Ok(Expiry::None);
        }
        let zero_s = (dt_s - lifetime_s).min(self.grace_s);
        let off_s = dt_s - lifetime_s - zero_s;
        plant.try_advance(lifetime_s, VoltageVector::V0)?;
        if off_s >= PLANT_CLOCK_RESOLUTION_S {
            plant.try_advance_inverter(zero_s, InverterCommand::GatesOff)?;
            plant.try_advance_inverter(off_s, next)?;
            Ok(Expiry::GatesOff)
        } else {
            plant.try_advance_inverter(dt_s - lifetime_s, next)?;
            Ok(Expiry::ZeroVector)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_plant::PlantConfig;

    fn plant_with(latched: InverterCommand) -> Plant {
        let mut p = Plant::new(PlantConfig::default());
        p.try_advance_inverter(0.0, latched).unwrap();
        p
    }

    #[test]
    fn stages_follow_the_gap() {
        let expiry = VectorExpiry::from_periods(1.25, 0.5);
        let v = InverterCommand::Vector(VoltageVector::V2);
        let cases = [
            (1.0, Expiry::None),
            (1.5, Expiry::ZeroVector),
            (1.75, Expiry::ZeroVector),
            (3.0, Expiry::GatesOff),
        ];
        for (periods, want) in cases {
            let mut p = plant_with(v);
            let got = expiry
                .advance(&mut p, periods * SAMPLE_PERIOD_S, v)
                .unwrap();
            assert_eq!(got, want, "{periods} periods");
            assert!((p.time_s() - periods * SAMPLE_PERIOD_S).abs() < 1e-12);
            assert_eq!(p.latched_command(), v);
        }
        // Gates already off: nothing expires.
        let mut p = plant_with(InverterCommand::GatesOff);
        assert_eq!(expiry.advance(&mut p, 1.0, v).unwrap(), Expiry::None);
    }

    #[test]
    fn a_refused_advance_is_an_error() {
        let expiry = VectorExpiry::from_periods(1.25, 0.0);
        let mut p = plant_with(InverterCommand::GatesOff);
        assert!(expiry
            .advance(&mut p, f64::NAN, InverterCommand::GatesOff)
            .is_err());
        let v = InverterCommand::Vector(VoltageVector::V1);
        let mut p = plant_with(v);
        assert!(expiry.advance(&mut p, 2.0, v).is_err());
    }
}
