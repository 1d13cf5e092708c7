//! Hysteresis comparators of DTC. Both keep state: inside the band the
//! output stays what it was, which is what makes them hysteresis and not a
//! sign function.

use crate::error::{positive, ConfigError};

/// Two-level flux comparator on `error = |psi|* - |psi|` (Wb).
///
/// Demands "flux up" once the error exceeds `+band`, "flux down" once it
/// falls below `-band`, and keeps its last demand in between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluxComparator {
    band_wb: f64,
    flux_up: bool,
}

impl FluxComparator {
    /// `band_wb` is the half-width of the band, Wb.
    pub fn new(band_wb: f64) -> Result<Self, ConfigError> {
        Ok(Self {
            band_wb: positive("flux_band_wb", band_wb)?,
            flux_up: true,
        })
    }

    /// Feed the flux error (reference minus estimate), get "flux up?".
    /// A NaN error keeps the last demand.
    #[inline]
    pub fn update(&mut self, error_wb: f64) -> bool {
        if error_wb > self.band_wb {
            self.flux_up = true;
        } else if error_wb < -self.band_wb {
            self.flux_up = false;
        }
        self.flux_up
    }

    /// The present decision: more flux.
    pub fn flux_up(&self) -> bool {
        self.flux_up
    }

    /// Half-width of the band, Wb.
    pub fn band_wb(&self) -> f64 {
        self.band_wb
    }

    /// Back to "flux up" (a drive starts by building flux).
    pub fn reset(&mut self) {
        self.flux_up = true;
    }
}

/// What the torque comparator asks of the switching table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum TorqueDemand {
    /// Raise the torque.
    Increase,
    #[default]
    /// Keep the torque (a zero vector).
    Hold,
    /// Lower the torque.
    Decrease,
}

/// Three-level torque comparator on `error = Te* - Te` (N m).
///
/// From `Hold` it switches to `Increase` when the error exceeds `+band` and
/// to `Decrease` below `-band`. `Increase` lasts until the error has been
/// driven back to zero (then `Hold`) or beyond `-band` (then `Decrease`);
/// `Decrease` symmetrically. So torque rises to the reference and then rests
/// on zero vectors until it has drifted a whole band away again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueComparator {
    band_nm: f64,
    demand: TorqueDemand,
}

impl TorqueComparator {
    /// `band_nm` is the half-width of the band, N m.
    pub fn new(band_nm: f64) -> Result<Self, ConfigError> {
        Ok(Self {
            band_nm: positive("torque_band_nm", band_nm)?,
            demand: TorqueDemand::Hold,
        })
    }

    /// Feed the torque error (reference minus estimate), get the demand.
    /// A NaN error keeps the last demand.
    #[inline]
    pub fn update(&mut self, error_nm: f64) -> TorqueDemand {
        use TorqueDemand::*;
        let b = self.band_nm;
        self.demand = match self.demand {
            _ if error_nm > b => Increase,
            _ if error_nm < -b => Decrease,
            Increase if error_nm <= 0.0 => Hold,
            Decrease if error_nm >= 0.0 => Hold,
            keep => keep,
        };
        self.demand
    }

    /// The present demand.
    pub fn demand(&self) -> TorqueDemand {
        self.demand
    }

    /// Half-width of the band, N m.
    pub fn band_nm(&self) -> f64 {
        self.band_nm
    }

    /// Back to `Hold`.
    pub fn reset(&mut self) {
        self.demand = TorqueDemand::Hold;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use TorqueDemand::*;

    #[test]
    fn flux_comparator_has_memory_inside_the_band() {
        let mut c = FluxComparator::new(0.01).unwrap();
        assert!(c.update(0.0)); // starts "up"
        assert!(c.update(-0.009)); // still inside the band: keep
        assert!(!c.update(-0.011)); // crossed -band
        assert!(!c.update(0.0)); // inside: keep "down"
        assert!(!c.update(0.009));
        assert!(c.update(0.0101)); // crossed +band
        assert!(c.update(f64::NAN));
        assert!(FluxComparator::new(0.0).is_err());
        assert!(FluxComparator::new(f64::NAN).is_err());
    }

    #[test]
    fn torque_comparator_three_levels_with_hysteresis() {
        let mut c = TorqueComparator::new(0.1).unwrap();
        let seq = [
            (0.05, Hold),     // inside the band from Hold: stay
            (0.11, Increase), // beyond +band
            (0.05, Increase), // still short of the reference: keep raising
            (0.0, Hold),      // reference reached
            (-0.05, Hold),    // drifting inside the band
            (-0.11, Decrease),
            (-0.05, Decrease),
            (0.02, Hold),
            (0.2, Increase),
            (-0.2, Decrease), // a jump straight across the band
            (f64::NAN, Decrease),
        ];
        for (i, (err, want)) in seq.iter().enumerate() {
            assert_eq!(c.update(*err), *want, "step {i}, error {err}");
        }
        c.reset();
        assert_eq!(c.demand(), Hold);
        assert!(TorqueComparator::new(-1.0).is_err());
    }
}
