//! Our improved composite law (FTC+FTDO+), a fourth controller beside the
//! paper's three. Same FTDO (eq. 9, implicit, fed the delayed saturated
//! torque), same torque limit; what changes (docs/control.md, "Tuning"):
//!
//! 1. the set-point goes through a jerk-limited, near time-optimal
//!    [`ReferenceShaper`] inside the controller, and eq. 12's `J dw*/dt`
//!    feed-forward takes the profile's acceleration `lead` samples early,
//!    so the torque arrives when the profile needs it (one sample of drive
//!    delay plus the DTC's torque rise). The feedback compares with the
//!    profile `lead` samples late, the one that feed-forward has produced.
//!    A step then needs no saturated feedback and lands without overshoot;
//! 2. the feedback is linear plus fractional power,
//!    `kp e + kf e0 sig(e/e0)^alpha`: the linear part gives the small-signal
//!    bandwidth, the fractional part finite-time convergence near `e = 0`
//!    without the unbounded local gain of a pure fractional power at large
//!    `kf`.
//!
//! The DTC, speed estimator and torque limit are the same as the paper's
//! controllers get (DTC delay compensation would cut every controller's
//! ripple alike, so it is left out of the comparison).
//!
//! With the profile `(w*_k, a*_k)` computed this sample:
//! `Te*_k = sat( J (a*_k + kp e + kf e0 sig(e/e0)^alpha - r2) )`,
//! `e = w*_{k-lead} - w_k`.

use super::ftc::push;
use super::{Handover, SpeedController, SpeedLoopInput, TorqueLimit};
use crate::delay::ActuationDelay;
use crate::error::{in_range, positive, ConfigError};
use crate::fpow::SignedPower;
use crate::ftdo::{Ftdo, FtdoConfig};
use crate::reference::{ReferenceShaper, ReferenceShaperConfig};
use pmsm_core::{MotorParams, SAMPLE_PERIOD_S};

/// Longest feed-forward lead, samples.
pub const MAX_LEAD_SAMPLES: usize = 4;

/// Gains of FTC+FTDO+ (units as in the other speed controllers: everything
/// an acceleration, `Te* = J (...)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FtcFtdoPlusConfig {
    /// Linear gain, 1/s.
    pub kp: f64,
    /// Fractional-power gain, 1/s (its term equals `kf e` at `|e| = e0`).
    pub kf: f64,
    /// `0 < alpha <= 1`.
    pub alpha: f64,
    /// Normalising speed, rad/s.
    pub e0_rad_s: f64,
    /// FTDO `lambda1` (dimensionless).
    pub lambda1: f64,
    /// FTDO `lambda2` (dimensionless).
    pub lambda2: f64,
    /// FTDO Lipschitz bound `l`, rad/s^3.
    pub l: f64,
    /// Set-point profile; `None` passes the caller's reference through.
    pub shaper: Option<ReferenceShaperConfig>,
    /// Samples by which the feed-forward leads the feedback reference
    /// (`0..=MAX_LEAD_SAMPLES`).
    pub lead_samples: usize,
    /// Torque-reference limit.
    pub limit: TorqueLimit,
}

impl FtcFtdoPlusConfig {
    /// The FTDO part of this configuration.
    pub fn ftdo(&self) -> FtdoConfig {
        FtdoConfig {
            lambda1: self.lambda1,
            lambda2: self.lambda2,
            l: self.l,
        }
    }
}

impl Default for FtcFtdoPlusConfig {
    /// The tuned values: [`super::design::ftc_ftdo_plus`].
    fn default() -> Self {
        super::design::ftc_ftdo_plus(&super::design::LoopDesign::TUNED)
    }
}

/// FTC+FTDO+. See the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct FtcFtdoPlus {
    config: FtcFtdoPlusConfig,
    j_kg_m2: f64,
    /// `sig(x)^alpha`, tabulated for the configured `alpha`.
    power: SignedPower,
    ftdo: Ftdo,
    shaper: Option<ReferenceShaper>,
    /// Profile speeds of the last `lead + 1` samples, newest first.
    profile_rad_s: [f64; MAX_LEAD_SAMPLES + 1],
    started: bool,
    /// `[u_{k-1}, u_{k-2}, u_{k-3}]`, saturated `Te*/J` (the FTDO gets
    /// the one that acted over `[t_{k-1}, t_k]`: `u_{k-2}` with one sample
    /// of delay, `u_{k-3}` with two).
    u_history_rad_s2: [f64; 3],
    /// The actuation delay in periods: the index of that input, and the
    /// feed-forward lead's extra samples beyond the first.
    delay_periods: usize,
    last_torque_nm: f64,
    /// The last reference the shaper was asked to reach (for coasting).
    last_target_rad_s: f64,
}

impl FtcFtdoPlus {
    /// A period without a measurement: the profile keeps its pace (time
    /// passed for the reference too).
    fn pace_profile(&mut self) {
        if let (Some(shaper), true) = (self.shaper.as_mut(), self.started) {
            let (w, _) = shaper.step(self.last_target_rad_s);
            self.profile_rad_s.copy_within(0..MAX_LEAD_SAMPLES, 1);
            self.profile_rad_s[0] = w;
        }
    }

    /// At the project's sample period.
    pub fn new(config: FtcFtdoPlusConfig, motor: &MotorParams) -> Result<Self, ConfigError> {
        Self::with_sample_period(config, motor, SAMPLE_PERIOD_S)
    }

    /// At another sample period, s.
    pub fn with_sample_period(
        config: FtcFtdoPlusConfig,
        motor: &MotorParams,
        sample_period_s: f64,
    ) -> Result<Self, ConfigError> {
        positive("kp", config.kp)?;
        in_range("kf", config.kf, 0.0, 1e9)?;
        in_range("alpha", config.alpha, 1e-3, 1.0)?;
        positive("e0_rad_s", config.e0_rad_s)?;
        in_range(
            "lead_samples",
            config.lead_samples as f64,
            0.0,
            MAX_LEAD_SAMPLES as f64,
        )?;
        config.limit.validated()?;
        let shaper = match config.shaper {
            Some(s) => Some(ReferenceShaper::new(s, sample_period_s)?),
            None => None,
        };
        Ok(Self {
            config,
            j_kg_m2: positive("j_kg_m2", motor.j_kg_m2)?,
            power: SignedPower::new(config.alpha),
            ftdo: Ftdo::new(config.ftdo(), sample_period_s)?,
            shaper,
            profile_rad_s: [0.0; MAX_LEAD_SAMPLES + 1],
            started: false,
            u_history_rad_s2: [0.0; 3],
            delay_periods: ActuationDelay::OneSample.periods(),
            last_torque_nm: 0.0,
            last_target_rad_s: 0.0,
        })
    }

    /// Its configuration.
    pub fn config(&self) -> FtcFtdoPlusConfig {
        self.config
    }

    /// Its disturbance observer.
    pub fn ftdo(&self) -> &Ftdo {
        &self.ftdo
    }

    /// The configured lead, which assumes one sample of actuation delay,
    /// plus each further period of delay (at most [`MAX_LEAD_SAMPLES`]).
    pub fn lead_samples(&self) -> usize {
        (self.config.lead_samples + self.delay_periods - 1).min(MAX_LEAD_SAMPLES)
    }

    /// `kp e + kf e0 sig(e/e0)^alpha`, rad/s^2.
    fn feedback(&self, error_rad_s: f64) -> f64 {
        let c = &self.config;
        c.kp * error_rad_s + c.kf * c.e0_rad_s * self.power.eval(error_rad_s / c.e0_rad_s)
    }

    /// `(feedback reference, feed-forward acceleration)` for this sample.
    fn reference(&mut self, input: &SpeedLoopInput) -> (f64, f64) {
        let Some(shaper) = self.shaper.as_mut() else {
            return (input.omega_ref_rad_s, input.omega_ref_dot_rad_s2);
        };
        if !self.started {
            // Start the profile at the measured speed, at rest.
            shaper.reset_to(input.omega_meas_rad_s);
            self.profile_rad_s = [shaper.omega_rad_s(); MAX_LEAD_SAMPLES + 1];
            self.started = true;
        }
        self.last_target_rad_s = input.omega_ref_rad_s;
        let (w, a) = shaper.step(input.omega_ref_rad_s);
        self.profile_rad_s.copy_within(0..MAX_LEAD_SAMPLES, 1);
        self.profile_rad_s[0] = w;
        // The caller's own dw*/dt (if any) is added: a shaped reference
        // from outside keeps its feed-forward.
        (
            self.profile_rad_s[self.lead_samples()],
            a + input.omega_ref_dot_rad_s2,
        )
    }
}

impl SpeedController for FtcFtdoPlus {
    fn step(&mut self, input: &SpeedLoopInput) -> f64 {
        let Some(input) = input.bounded() else {
            return self.last_torque_nm;
        };
        self.ftdo.update(
            input.omega_meas_rad_s,
            self.u_history_rad_s2[self.delay_periods],
        );
        let (w_ref, a_ff) = self.reference(&input);
        let e = w_ref - input.omega_meas_rad_s;
        let j = self.j_kg_m2;
        let accel = a_ff + self.feedback(e) - self.ftdo.r2_rad_s2();
        let te = self.config.limit.clamp(j * accel);
        push(&mut self.u_history_rad_s2, te / j);
        self.last_torque_nm = te;
        te
    }

    fn coast_unpowered(&mut self) -> f64 {
        self.ftdo.predict(0.0);
        push(&mut self.u_history_rad_s2, 0.0);
        self.pace_profile();
        self.last_torque_nm
    }

    fn preset(&mut self, h: &Handover) {
        self.reset();
        let (w, te) = (h.omega_meas_rad_s, h.torque_ref_nm);
        if !(te.is_finite()
            && h.omega_ref_rad_s.is_finite()
            && self.ftdo.preset(w, h.disturbance_rad_s2))
        {
            self.ftdo.reset();
            return;
        }
        if let Some(shaper) = self.shaper.as_mut() {
            // The profile goes on from the measured speed.
            shaper.reset_to(w);
            self.profile_rad_s = [shaper.omega_rad_s(); MAX_LEAD_SAMPLES + 1];
            self.started = true;
            self.last_target_rad_s = h.omega_ref_rad_s;
        }
        let te = self.config.limit.clamp(te);
        self.u_history_rad_s2 = [te / self.j_kg_m2; 3];
        self.last_torque_nm = te;
    }

    fn reset(&mut self) {
        self.ftdo.reset();
        if let Some(s) = self.shaper.as_mut() {
            s.reset_to(0.0);
        }
        self.profile_rad_s = [0.0; MAX_LEAD_SAMPLES + 1];
        self.started = false;
        self.u_history_rad_s2 = [0.0; 3];
        self.last_torque_nm = 0.0;
        self.last_target_rad_s = 0.0;
    }

    fn set_actuation_delay(&mut self, delay: ActuationDelay) {
        self.delay_periods = delay.periods();
    }

    fn name(&self) -> &'static str {
        "FTC+FTDO+"
    }

    fn disturbance_estimate_rad_s2(&self) -> Option<f64> {
        Some(self.ftdo.r2_rad_s2())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::units::rpm_to_rad_s;

    fn plus() -> FtcFtdoPlus {
        FtcFtdoPlus::new(FtcFtdoPlusConfig::default(), &MotorParams::PAPER_TABLE1).unwrap()
    }

    #[test]
    fn a_step_is_followed_through_the_profile_not_the_limit() {
        // At the first sample of a 1000 rpm step the torque asked for is
        // the profile's (jerk-limited) feed-forward, far below the limit a
        // plain step would demand.
        let mut c = plus();
        let te = c.step(&SpeedLoopInput {
            omega_ref_rad_s: rpm_to_rad_s(1000.0),
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: 0.0,
        });
        assert!(te > 0.0 && te < 0.5, "{te}");
    }

    #[test]
    fn feedback_is_linear_plus_fractional() {
        let c = plus();
        let cfg = c.config();
        let at_e0 = c.feedback(cfg.e0_rad_s);
        assert!((at_e0 - (cfg.kp + cfg.kf) * cfg.e0_rad_s).abs() < 1e-9);
        assert!((c.feedback(-cfg.e0_rad_s) + at_e0).abs() < 1e-9);
        // Steeper than its linear part near zero (finite time).
        assert!(c.feedback(1e-3) > (cfg.kp + cfg.kf) * 1e-3);
    }

    #[test]
    fn without_shaper_it_passes_the_reference_through() {
        let cfg = FtcFtdoPlusConfig {
            shaper: None,
            ..FtcFtdoPlusConfig::default()
        };
        let mut c = FtcFtdoPlus::new(cfg, &MotorParams::PAPER_TABLE1).unwrap();
        let te = c.step(&SpeedLoopInput {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: 0.0,
        });
        assert_eq!(te, 4.0);
    }

    #[test]
    fn rejects_bad_config() {
        let m = MotorParams::PAPER_TABLE1;
        let good = FtcFtdoPlusConfig::default();
        let bad = [
            FtcFtdoPlusConfig { kp: 0.0, ..good },
            FtcFtdoPlusConfig { kf: -1.0, ..good },
            FtcFtdoPlusConfig { alpha: 2.0, ..good },
            FtcFtdoPlusConfig {
                lead_samples: MAX_LEAD_SAMPLES + 1,
                ..good
            },
            FtcFtdoPlusConfig {
                lambda2: 1.0,
                ..good
            },
        ];
        for cfg in bad {
            assert!(FtcFtdoPlus::new(cfg, &m).is_err(), "{cfg:?}");
        }
    }
}
