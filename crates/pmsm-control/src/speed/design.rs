//! The fair tuning rule: every speed controller from one loop design.
//!
//! All three paper controllers get the same linear loop bandwidth `wc`
//! (rad/s) and their disturbance estimators the same multiple `m` of it:
//!
//! - P+ESO: `kp = wc` (ideal loop `de/dt = -wc e` once `z2 = d`), both ESO
//!   poles at `p = m wc`.
//! - PI: `kp = wc`, `ki = wc^2 / 4` (zero at `wc / 4`, crossover about
//!   `wc`, 76 degrees of phase margin before the delays). The integrator is
//!   the PI's only disturbance estimate; it cannot sit at `m wc` without
//!   turning the loop oscillatory, which is the structural weakness the
//!   paper compares against.
//! - FTC+FTDO: `kp = wc` (eq. 12's feedback equals `wc e` at `|e| = e0`),
//!   the paper's `alpha`, and the FTDO's `l` chosen so that its guaranteed
//!   convergence time on the design load step equals the time the ESO at
//!   `m wc` needs to learn 98 % of it, `5.83 / (m wc)`. `lambda1`, `lambda2`
//!   are the paper's experimental ones (dimensionless).
//!
//! [`LoopDesign::TUNED`] holds the values chosen by the sweep of
//! `crates/pmsm-experiment/examples/tune.rs` (docs/control.md, "Tuning").

use super::{FtcFtdoConfig, FtcFtdoPlusConfig, PEsoConfig, PiConfig, TorqueLimit};
use crate::ftdo::{Ftdo, FtdoConfig};
use crate::reference::ReferenceShaperConfig;
use pmsm_core::{MotorParams, SAMPLE_PERIOD_S};

/// `x` with `(1 + x) e^-x = 0.02`: a double real pole at `-p` brings a step
/// estimate to 98 % at `t = x / p`.
pub const DOUBLE_POLE_98_PCT: f64 = 5.8339;

/// Bandwidth of the angle-tracking speed estimator shared by every
/// controller (`DriveConfig::default`), rad/s. Twice the estimator's own
/// default: the sweep shows it cuts the load-step drop of every controller
/// (the estimator's lag is the largest delay between the load and the
/// speed loop) while the ripple stays within that of the DTC itself.
pub const SPEED_ESTIMATOR_BANDWIDTH_RAD_S: f64 = 4000.0;

/// One design for every controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopDesign {
    /// Linear loop bandwidth `wc`, rad/s (= every `kp`, 1/s).
    pub bandwidth_rad_s: f64,
    /// Disturbance estimator speed as a multiple of `wc`.
    pub observer_multiple: f64,
    /// Load step the FTDO is sized for, as an acceleration, rad/s^2 (> 0).
    pub design_disturbance_rad_s2: f64,
    /// eq. 12's exponent.
    pub ftc_alpha: f64,
    /// eq. 12's normalising speed, rad/s.
    pub ftc_e0_rad_s: f64,
    /// FTDO `lambda1` (dimensionless).
    pub ftdo_lambda1: f64,
    /// FTDO `lambda2` (dimensionless).
    pub ftdo_lambda2: f64,
    /// The torque limit every controller gets.
    pub limit: TorqueLimit,
}

impl LoopDesign {
    /// The tuned design (see the module docs and docs/control.md).
    pub const TUNED: LoopDesign = LoopDesign {
        bandwidth_rad_s: 800.0,
        observer_multiple: 8.0,
        // The scenario's 2 N m load step on Table 1's J.
        design_disturbance_rad_s2: 2.0 / MotorParams::PAPER_TABLE1.j_kg_m2,
        ftc_alpha: 0.6,
        ftc_e0_rad_s: 10.0,
        ftdo_lambda1: FtdoConfig::PAPER_EXPERIMENT.lambda1,
        ftdo_lambda2: FtdoConfig::PAPER_EXPERIMENT.lambda2,
        limit: TorqueLimit::PROJECT,
    };

    /// Observer pole / FTDO speed `m wc`, rad/s.
    pub fn observer_rad_s(&self) -> f64 {
        self.observer_multiple * self.bandwidth_rad_s
    }
}

impl Default for LoopDesign {
    fn default() -> Self {
        Self::TUNED
    }
}

/// The PI of the design: `kp = wc`, `ki = wc^2 / 4`.
pub fn pi(d: &LoopDesign) -> PiConfig {
    let wc = d.bandwidth_rad_s;
    PiConfig {
        kp: wc,
        ki: wc * wc / 4.0,
        limit: d.limit,
    }
}

/// The P+ESO of the design: `kp = wc`, both ESO poles at `m wc`.
pub fn p_eso(d: &LoopDesign) -> PEsoConfig {
    PEsoConfig {
        kp: d.bandwidth_rad_s,
        observer_pole_rad_s: d.observer_rad_s(),
        limit: d.limit,
    }
}

/// The FTDO `l` (rad/s^3) whose convergence bound on `d.design_disturbance`
/// equals `DOUBLE_POLE_98_PCT / (m wc)`. For a step (`dd/dt = 0` after it)
/// the bound of [`Ftdo::settling_time_bound_s`] scales as `1 / l`, so one
/// evaluation at `l = 1` fixes it. Falls back to the paper-experiment `l`
/// if the gains admit no bound (`q >= 1`).
pub fn ftdo_l(d: &LoopDesign) -> f64 {
    let unit = FtdoConfig {
        lambda1: d.ftdo_lambda1,
        lambda2: d.ftdo_lambda2,
        l: 1.0,
    };
    let target_s = DOUBLE_POLE_98_PCT / d.observer_rad_s();
    Ftdo::new(unit, SAMPLE_PERIOD_S)
        .ok()
        .and_then(|f| f.settling_time_bound_s(d.design_disturbance_rad_s2, 0.0))
        .filter(|t| t.is_finite() && *t > 0.0 && target_s > 0.0)
        .map_or(FtdoConfig::PAPER_EXPERIMENT.l, |t_at_unit_l| {
            t_at_unit_l / target_s
        })
}

/// The FTC+FTDO of the design: `kp = wc`, eq. 12's `alpha` and `e0`, the FTDO's `l` from [`ftdo_l`].
pub fn ftc_ftdo(d: &LoopDesign) -> FtcFtdoConfig {
    FtcFtdoConfig {
        kp: d.bandwidth_rad_s,
        alpha: d.ftc_alpha,
        e0_rad_s: d.ftc_e0_rad_s,
        lambda1: d.ftdo_lambda1,
        lambda2: d.ftdo_lambda2,
        l: ftdo_l(d),
        limit: d.limit,
    }
}

/// Our FTC+FTDO+ (not part of the fair comparison; its own choices,
/// docs/control.md): the same `kp = wc` and FTDO as FTC+FTDO, plus a
/// fractional term of gain `PLUS_FRACTIONAL_SHARE wc`, and the shaped
/// set-point with a feed-forward lead.
pub fn ftc_ftdo_plus(d: &LoopDesign) -> FtcFtdoPlusConfig {
    let ftc = ftc_ftdo(d);
    FtcFtdoPlusConfig {
        kp: d.bandwidth_rad_s,
        kf: PLUS_FRACTIONAL_SHARE * d.bandwidth_rad_s,
        alpha: d.ftc_alpha,
        e0_rad_s: d.ftc_e0_rad_s,
        lambda1: ftc.lambda1,
        lambda2: ftc.lambda2,
        l: ftc.l,
        shaper: Some(ReferenceShaperConfig {
            max_accel_rad_s2: PLUS_PROFILE_TORQUE_SHARE * d.limit.max_nm
                / MotorParams::PAPER_TABLE1.j_kg_m2,
            max_jerk_rad_s3: PLUS_PROFILE_JERK_RAD_S3,
        }),
        lead_samples: PLUS_LEAD_SAMPLES,
        limit: d.limit,
    }
}

/// FTC+FTDO+'s fractional gain as a share of `wc`.
pub const PLUS_FRACTIONAL_SHARE: f64 = 0.5;
/// Share of the torque limit the set-point profile accelerates with; the
/// rest is headroom for the feedback.
pub const PLUS_PROFILE_TORQUE_SHARE: f64 = 0.9;
/// Jerk of the profile, rad/s^3: the rate the DTC can raise the torque at
/// start-up (about 4,000 N m/s with the full bus on a standing motor, i.e.
/// 30e6 rad/s^3 for this J), with margin.
pub const PLUS_PROFILE_JERK_RAD_S3: f64 = 25e6;
/// Feed-forward lead, samples: the drive's one-sample delay plus about one
/// sample of DTC torque rise.
pub const PLUS_LEAD_SAMPLES: usize = 2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ftdo_bound_matches_the_eso_learning_time() {
        let d = LoopDesign::TUNED;
        let cfg = ftc_ftdo(&d);
        let ftdo = Ftdo::new(cfg.ftdo(), SAMPLE_PERIOD_S).unwrap();
        let bound = ftdo
            .settling_time_bound_s(d.design_disturbance_rad_s2, 0.0)
            .unwrap();
        let eso = DOUBLE_POLE_98_PCT / p_eso(&d).observer_pole_rad_s;
        assert!((bound - eso).abs() < 1e-9 * eso, "{bound} vs {eso}");
    }

    #[test]
    fn double_pole_constant_is_the_98_pct_time() {
        let x = DOUBLE_POLE_98_PCT;
        assert!(((1.0 + x) * libm::exp(-x) - 0.02).abs() < 1e-5);
    }

    #[test]
    fn one_bandwidth_for_all() {
        let d = LoopDesign::TUNED;
        let wc = d.bandwidth_rad_s;
        assert_eq!(pi(&d).kp, wc);
        assert_eq!(p_eso(&d).kp, wc);
        assert_eq!(ftc_ftdo(&d).kp, wc);
        assert_eq!(pi(&d).ki, wc * wc / 4.0);
    }
}
