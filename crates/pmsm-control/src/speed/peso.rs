//! P controller with a second-order linear extended state observer.

use super::{Handover, SpeedController, SpeedLoopInput, TorqueLimit};
use crate::delay::ActuationDelay;
use crate::error::{in_range, positive, ConfigError};
use crate::limits::{bound, MAX_ACCEL_RAD_S2, MAX_SPEED_RAD_S};
use pmsm_core::{MotorParams, SAMPLE_PERIOD_S};

/// `Te* = J (dw*/dt + kp e - z2)`, ESO poles both at `-p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PEsoConfig {
    /// 1/s.
    pub kp: f64,
    /// Observer pole p, rad/s (both poles at -p). Requires `p h <= 1`.
    pub observer_pole_rad_s: f64,
    pub limit: TorqueLimit,
}

impl Default for PEsoConfig {
    /// The tuned gains: [`super::design::LoopDesign::TUNED`].
    fn default() -> Self {
        super::design::p_eso(&super::design::LoopDesign::TUNED)
    }
}

/// P + ESO. The observer (b0 = 1/J) runs on the *saturated* torque, so it
/// sees what the plant got and needs no separate anti-windup:
///
/// ```text
/// z1+ = z1 + h (z2 + u_{k-1} + 2p (w - z1)),   z2+ = z2 + h p^2 (w - z1),   u = sat(Te*)/J
/// ```
///
/// (forward Euler: the discrete poles are exactly `1 - p h`, double; `u_{k-1}`
/// because of the drive's one-sample delay, `u_{k-2}` with two samples).
/// `z1 ~ w`, `z2 ~ +d`.
#[derive(Debug, Clone, PartialEq)]
pub struct PEso {
    config: PEsoConfig,
    j_kg_m2: f64,
    period_s: f64,
    beta1: f64,
    beta2: f64,
    z1_rad_s: f64,
    z2_rad_s2: f64,
    initialised: bool,
    /// `[u_{k-1}, u_{k-2}]`: entry `d - 1` (d = the delay in periods) is
    /// the input acting over `[t_k, t_{k+1}]`, the interval the observer
    /// predicts across.
    u_history_rad_s2: [f64; 2],
    /// `d - 1`.
    acting: usize,
    last_torque_nm: f64,
}

impl PEso {
    pub fn new(config: PEsoConfig, motor: &MotorParams) -> Result<Self, ConfigError> {
        Self::with_sample_period(config, motor, SAMPLE_PERIOD_S)
    }

    pub fn with_sample_period(
        config: PEsoConfig,
        motor: &MotorParams,
        sample_period_s: f64,
    ) -> Result<Self, ConfigError> {
        positive("kp", config.kp)?;
        let p = positive("observer_pole_rad_s", config.observer_pole_rad_s)?;
        let h = positive("sample_period_s", sample_period_s)?;
        in_range("observer_pole_rad_s * period", p * h, 0.0, 1.0)?;
        config.limit.validated()?;
        Ok(Self {
            config,
            j_kg_m2: positive("j_kg_m2", motor.j_kg_m2)?,
            period_s: h,
            beta1: 2.0 * p,
            beta2: p * p,
            z1_rad_s: 0.0,
            z2_rad_s2: 0.0,
            initialised: false,
            u_history_rad_s2: [0.0; 2],
            acting: ActuationDelay::OneSample.periods() - 1,
            last_torque_nm: 0.0,
        })
    }

    pub fn config(&self) -> PEsoConfig {
        self.config
    }
}

impl SpeedController for PEso {
    fn step(&mut self, input: &SpeedLoopInput) -> f64 {
        let Some(input) = input.bounded() else {
            return self.last_torque_nm;
        };
        let w = input.omega_meas_rad_s;
        if !self.initialised {
            self.z1_rad_s = w;
            self.z2_rad_s2 = 0.0;
            self.initialised = true;
        }
        let j = self.j_kg_m2;
        let e = input.omega_ref_rad_s - w;
        let te = self
            .config
            .limit
            .clamp(j * (input.omega_ref_dot_rad_s2 + self.config.kp * e - self.z2_rad_s2));
        let innovation = w - self.z1_rad_s;
        let h = self.period_s;
        self.z1_rad_s = bound(
            self.z1_rad_s
                + h * (self.z2_rad_s2
                    + self.u_history_rad_s2[self.acting]
                    + self.beta1 * innovation),
            2.0 * MAX_SPEED_RAD_S,
        );
        self.z2_rad_s2 = bound(
            self.z2_rad_s2 + h * self.beta2 * innovation,
            MAX_ACCEL_RAD_S2,
        );
        self.u_history_rad_s2 = [te / j, self.u_history_rad_s2[0]];
        self.last_torque_nm = te;
        te
    }

    fn preset(&mut self, h: &Handover) {
        self.reset();
        let (w, te, d) = (h.omega_meas_rad_s, h.torque_ref_nm, h.disturbance_rad_s2);
        if !(w.is_finite() && te.is_finite() && d.is_finite()) {
            return;
        }
        let te = self.config.limit.clamp(te);
        self.z1_rad_s = bound(w, MAX_SPEED_RAD_S);
        self.z2_rad_s2 = bound(d, MAX_ACCEL_RAD_S2);
        self.initialised = true;
        self.u_history_rad_s2 = [te / self.j_kg_m2; 2];
        self.last_torque_nm = te;
    }

    fn coast_unpowered(&mut self) -> f64 {
        if self.initialised {
            self.z1_rad_s = bound(
                self.z1_rad_s + self.period_s * self.z2_rad_s2,
                2.0 * MAX_SPEED_RAD_S,
            );
        }
        self.u_history_rad_s2 = [0.0, self.u_history_rad_s2[0]];
        self.last_torque_nm
    }

    fn reset(&mut self) {
        self.z1_rad_s = 0.0;
        self.z2_rad_s2 = 0.0;
        self.initialised = false;
        self.u_history_rad_s2 = [0.0; 2];
        self.last_torque_nm = 0.0;
    }

    fn set_actuation_delay(&mut self, delay: ActuationDelay) {
        self.acting = delay.periods() - 1;
    }

    fn name(&self) -> &'static str {
        "P+ESO"
    }

    fn disturbance_estimate_rad_s2(&self) -> Option<f64> {
        Some(self.z2_rad_s2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eso_learns_plus_d() {
        // Open loop with a tiny gain: w_dot = u + d with d = -5000.
        let m = MotorParams::PAPER_TABLE1;
        let cfg = PEsoConfig {
            kp: 1e-9,
            ..PEsoConfig::default()
        };
        let mut c = PEso::new(cfg, &m).unwrap();
        let h = SAMPLE_PERIOD_S;
        let (mut w, d) = (50.0, -5000.0);
        for _ in 0..4000 {
            let te = c.step(&SpeedLoopInput {
                omega_ref_rad_s: 50.0,
                omega_ref_dot_rad_s2: 0.0,
                omega_meas_rad_s: w,
            });
            w += h * (te / m.j_kg_m2 + d);
        }
        let z2 = c.disturbance_estimate_rad_s2().unwrap();
        assert!((z2 - d).abs() < 1.0, "z2 = {z2}");
    }

    #[test]
    fn rejects_a_pole_beyond_the_sample_rate() {
        let m = MotorParams::PAPER_TABLE1;
        let cfg = PEsoConfig {
            observer_pole_rad_s: 1e5,
            ..PEsoConfig::default()
        };
        assert!(PEso::new(cfg, &m).is_err());
    }
}
