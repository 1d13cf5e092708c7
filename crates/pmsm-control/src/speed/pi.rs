//! PI speed controller with clamping anti-windup.

use super::{Handover, SpeedController, SpeedLoopInput, TorqueLimit};
use crate::error::{positive, ConfigError};
use pmsm_core::{MotorParams, SAMPLE_PERIOD_S};

/// `Te* = J (kp e + ki integral(e))`, `e = w* - w` in rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiConfig {
    /// 1/s.
    pub kp: f64,
    /// 1/s^2.
    pub ki: f64,
    pub limit: TorqueLimit,
}

impl PiConfig {
    /// Closed loop `s^2 + kp s + ki` with a double pole at `-omega_n`:
    /// `kp = 2 omega_n`, `ki = omega_n^2`.
    pub fn critically_damped(omega_n_rad_s: f64, limit: TorqueLimit) -> Self {
        Self {
            kp: 2.0 * omega_n_rad_s,
            ki: omega_n_rad_s * omega_n_rad_s,
            limit,
        }
    }
}

impl Default for PiConfig {
    /// The tuned gains: [`super::design::LoopDesign::TUNED`].
    fn default() -> Self {
        super::design::pi(&super::design::LoopDesign::TUNED)
    }
}

/// PI controller. Anti-windup by clamping (conditional integration): the
/// integrator stops while the output is saturated and the error pushes it
/// further into saturation, and the integral term alone never exceeds the
/// limit. So after the torque-limited start the integrator holds only what
/// the unsaturated loop needs and the overshoot stays that of the linear
/// loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Pi {
    config: PiConfig,
    j_kg_m2: f64,
    period_s: f64,
    integral_rad: f64,
    last_torque_nm: f64,
}

impl Pi {
    /// At the project's sample period.
    pub fn new(config: PiConfig, motor: &MotorParams) -> Result<Self, ConfigError> {
        Self::with_sample_period(config, motor, SAMPLE_PERIOD_S)
    }

    pub fn with_sample_period(
        config: PiConfig,
        motor: &MotorParams,
        sample_period_s: f64,
    ) -> Result<Self, ConfigError> {
        positive("kp", config.kp)?;
        positive("ki", config.ki)?;
        config.limit.validated()?;
        Ok(Self {
            config,
            j_kg_m2: positive("j_kg_m2", motor.j_kg_m2)?,
            period_s: positive("sample_period_s", sample_period_s)?,
            integral_rad: 0.0,
            last_torque_nm: 0.0,
        })
    }

    pub fn config(&self) -> PiConfig {
        self.config
    }
}

impl SpeedController for Pi {
    fn step(&mut self, input: &SpeedLoopInput) -> f64 {
        let Some(input) = input.bounded() else {
            return self.last_torque_nm;
        };
        let PiConfig { kp, ki, limit } = self.config;
        let j = self.j_kg_m2;
        let e = input.omega_ref_rad_s - input.omega_meas_rad_s;
        let candidate = self.integral_rad + self.period_s * e;
        let unsaturated = j * (kp * e + ki * candidate);
        let winding_up = unsaturated.abs() > limit.max_nm && unsaturated * e > 0.0;
        if !winding_up {
            self.integral_rad = candidate;
        }
        let integral_max = limit.max_nm / (j * ki);
        self.integral_rad = self.integral_rad.clamp(-integral_max, integral_max);
        self.last_torque_nm = limit.clamp(j * (kp * e + ki * self.integral_rad));
        self.last_torque_nm
    }

    /// Holds: integrating an unmeasured error would be a guess.
    fn coast_unpowered(&mut self) -> f64 {
        self.last_torque_nm
    }

    fn preset(&mut self, h: &Handover) {
        self.reset();
        let (e, te) = (h.omega_ref_rad_s - h.omega_meas_rad_s, h.torque_ref_nm);
        if !(e.is_finite() && te.is_finite()) {
            return;
        }
        let PiConfig { kp, ki, limit } = self.config;
        let te = limit.clamp(te);
        let integral_max = limit.max_nm / (self.j_kg_m2 * ki);
        self.integral_rad = ((te / self.j_kg_m2 - kp * e) / ki).clamp(-integral_max, integral_max);
        self.last_torque_nm = te;
    }

    fn reset(&mut self) {
        self.integral_rad = 0.0;
        self.last_torque_nm = 0.0;
    }

    fn name(&self) -> &'static str {
        "PI"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_does_not_wind_up_in_saturation() {
        let m = MotorParams::PAPER_TABLE1;
        let mut pi = Pi::new(PiConfig::default(), &m).unwrap();
        let input = SpeedLoopInput {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: 0.0,
        };
        for _ in 0..10_000 {
            assert_eq!(pi.step(&input), 4.0);
        }
        // Held at the value reached when saturation began, far below the
        // 0.5 s * 100 rad/s = 50 rad a free integrator would hold.
        assert!(pi.integral_rad < 0.01, "{}", pi.integral_rad);
    }

    #[test]
    fn rejects_bad_gains() {
        let m = MotorParams::PAPER_TABLE1;
        let good = PiConfig::default();
        assert!(Pi::new(PiConfig { kp: -1.0, ..good }, &m).is_err());
        assert!(Pi::new(
            PiConfig {
                ki: f64::NAN,
                ..good
            },
            &m
        )
        .is_err());
        let no_limit = PiConfig {
            limit: TorqueLimit { max_nm: 0.0 },
            ..good
        };
        assert!(Pi::new(no_limit, &m).is_err());
    }
}
