//! Standstill detection for the end of a quick stop (CiA 402: the drive
//! leaves Quick stop active only once the motor has stopped, not when its
//! reference has reached zero).

use pmsm_core::units::rpm_to_rad_s;

/// `|speed|` below a threshold for a number of periods in a row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Standstill {
    threshold_rad_s: f64,
    periods_needed: u32,
    run: u32,
}

impl Standstill {
    pub(crate) fn new(threshold_rpm: f64, periods_needed: u32) -> Self {
        Standstill {
            threshold_rad_s: rpm_to_rad_s(threshold_rpm),
            periods_needed,
            run: 0,
        }
    }

    /// One period's speed estimate; true once the motor has been at
    /// standstill for the periods needed (a non-finite speed is not).
    pub(crate) fn observe(&mut self, omega_rad_s: f64) -> bool {
        self.run = if omega_rad_s.abs() < self.threshold_rad_s {
            self.run.saturating_add(1)
        } else {
            0
        };
        self.run >= self.periods_needed
    }

    /// Starts counting again (a new quick stop).
    pub(crate) fn restart(&mut self) {
        self.run = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn needs_the_periods_in_a_row_below_the_threshold() {
        let mut s = Standstill::new(10.0, 3);
        let slow = rpm_to_rad_s(9.0);
        assert!(!s.observe(slow));
        assert!(!s.observe(-slow));
        // A period above the threshold starts the count again.
        assert!(!s.observe(rpm_to_rad_s(11.0)));
        assert!(!s.observe(slow));
        assert!(!s.observe(slow));
        assert!(s.observe(slow));
        assert!(!s.observe(f64::NAN));
        s.restart();
        assert!(!s.observe(slow));
    }
}
