//! Number parsers for the command line, and the speed band `--wait`
//! waits for.

use pmsm_api::{Field, TelemetryWindow};

/// A finite number.
pub fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("'{s}' is not a finite number"))
    }
}

/// A finite number above zero.
pub fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{s} must be greater than 0"))
    }
}

/// A finite number, zero or more.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{s} must be 0 or more"))
    }
}

/// The band around a set-point when none is given: the paper's 2 % of the
/// set-point, at least 5 rpm (so that 0 rpm has a band).
pub fn default_band_rpm(setpoint_rpm: f64) -> f64 {
    (0.02 * setpoint_rpm.abs()).max(5.0)
}

/// `setpoint_rpm +- band_rpm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedBand {
    /// Centre, rpm.
    pub setpoint_rpm: f64,
    /// Half-width, rpm.
    pub band_rpm: f64,
}

/// What one telemetry window says about the wait.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Not yet.
    Outside,
    /// Every sample of the window, and the reference, inside the band.
    Inside,
    /// The drive stopped following the set-point: the reason.
    NotRunning(String),
}

impl SpeedBand {
    /// True when `v` lies in the band.
    pub fn holds(&self, v: f64) -> bool {
        (v - self.setpoint_rpm).abs() <= self.band_rpm
    }

    /// Judges one window: inside only if its minimum and maximum speed and
    /// its reference lie in the band (a dip within the window counts).
    pub fn judge(&self, w: &TelemetryWindow) -> Verdict {
        if w.state != "running" {
            let fault = if w.fault_code != 0 {
                format!(" (fault {})", w.fault_code)
            } else {
                String::new()
            };
            return Verdict::NotRunning(format!("the drive is {}{fault}, not running", w.state));
        }
        let (Some(speed), Some(reference)) = (
            w.values.get(&Field::SpeedRpm),
            w.values.get(&Field::SpeedRefRpm),
        ) else {
            return Verdict::Outside;
        };
        if self.holds(speed.min) && self.holds(speed.max) && self.holds(reference.last) {
            Verdict::Inside
        } else {
            Verdict::Outside
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_api::FieldStat;

    fn window(state: &str, min: f64, max: f64, reference: f64) -> TelemetryWindow {
        TelemetryWindow {
            seq: 0,
            period: 100,
            t_s: 0.005,
            samples: 10,
            lost: 0,
            loop_dropped: 0,
            state: state.into(),
            fault_code: 0,
            active_mask: None,
            latched_mask: None,
            warnings_mask: None,
            first_fault: None,
            last_command_id: None,
            values: [
                (
                    Field::SpeedRpm,
                    FieldStat {
                        last: max,
                        min,
                        max,
                    },
                ),
                (Field::SpeedRefRpm, FieldStat::new(reference)),
            ]
            .into(),
        }
    }

    #[test]
    fn a_dip_inside_the_window_keeps_it_outside() {
        let band = SpeedBand {
            setpoint_rpm: 1000.0,
            band_rpm: 20.0,
        };
        assert_eq!(
            band.judge(&window("running", 985.0, 1010.0, 1000.0)),
            Verdict::Inside
        );
        assert_eq!(
            band.judge(&window("running", 975.0, 1010.0, 1000.0)),
            Verdict::Outside
        );
        // Still ramping: the reference is not there yet.
        assert_eq!(
            band.judge(&window("running", 985.0, 990.0, 950.0)),
            Verdict::Outside
        );
        assert!(matches!(
            band.judge(&window("fault", 1000.0, 1000.0, 1000.0)),
            Verdict::NotRunning(m) if m.contains("fault")
        ));
    }

    #[test]
    fn parsers_refuse_what_no_option_means() {
        assert_eq!(finite("-3.5"), Ok(-3.5));
        assert!(finite("NaN").is_err());
        assert!(finite("inf").is_err());
        assert!(finite("fast").is_err());
        assert!(positive("0").is_err());
        assert!(non_negative("-0.1").is_err());
        assert_eq!(non_negative("0"), Ok(0.0));
        assert_eq!(default_band_rpm(1000.0), 20.0);
        assert_eq!(default_band_rpm(0.0), 5.0);
    }
}
