//! The paper's composite law: finite-time controller + FTDO (eq. 12).

use super::{Handover, SpeedController, SpeedLoopInput, TorqueLimit};
use crate::delay::ActuationDelay;
use crate::error::{in_range, positive, ConfigError};
use crate::fpow::SignedPower;
use crate::ftdo::{Ftdo, FtdoConfig};
use pmsm_core::{MotorParams, SAMPLE_PERIOD_S};

/// Gains of eq. 12 in the project's parametrisation:
///
/// `Te* = sat( J dw*/dt + J kp e0 sig(e / e0)^alpha - J r2 )`, `e = w* - w`.
///
/// `e0` normalises the fractional power so the gain keeps its units: the
/// term equals the linear `kp e` at `|e| = e0`, is steeper below (the
/// finite-time part: `de/dt = -kp e0 sig(e/e0)^alpha` reaches 0 within
/// `e0^alpha |e(0)|^(1-alpha) / (kp (1 - alpha))`) and gentler above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FtcFtdoConfig {
    /// 1/s.
    pub kp: f64,
    /// `0 < alpha <= 1` (the paper: 0.2; 1 makes the law linear).
    pub alpha: f64,
    /// Normalising speed e0, rad/s.
    pub e0_rad_s: f64,
    /// FTDO `lambda1` (dimensionless).
    pub lambda1: f64,
    /// FTDO `lambda2` (dimensionless).
    pub lambda2: f64,
    /// FTDO Lipschitz bound `l`, rad/s^3.
    pub l: f64,
    /// Torque-reference limit.
    pub limit: TorqueLimit,
}

impl FtcFtdoConfig {
    /// The FTDO part of this configuration.
    pub fn ftdo(&self) -> FtdoConfig {
        FtdoConfig {
            lambda1: self.lambda1,
            lambda2: self.lambda2,
            l: self.l,
        }
    }
}

impl Default for FtcFtdoConfig {
    /// The tuned gains: [`super::design::LoopDesign::TUNED`] (the paper's
    /// alpha and experimental lambdas, `l` from the design rule).
    fn default() -> Self {
        super::design::ftc_ftdo(&super::design::LoopDesign::TUNED)
    }
}

/// FTC + FTDO. The FTDO gets `u = sat(Te*)/J`, delayed like the drive
/// delays it: it sees the torque the plant can get, which is its
/// anti-windup. The `- J r2` term has the sign
/// that cancels `d` because `r2 ~ +d` (see [`crate::ftdo`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FtcFtdo {
    config: FtcFtdoConfig,
    j_kg_m2: f64,
    /// `sig(x)^alpha`, tabulated for the configured `alpha`.
    power: SignedPower,
    ftdo: Ftdo,
    /// `[u_{k-1}, u_{k-2}]`, saturated `Te*/J`. With the drive's one-sample
    /// delay `u_{k-2}` is what acted over `[t_{k-1}, t_k]`; feeding the FTDO
    /// `u_{k-1}` instead would make it "learn" the delay as a disturbance
    /// and, through `- J r2`, close a `z^2 - z + 1` loop: a sustained
    /// oscillation at one sixth of the sample rate. With two samples of
    /// delay `u_{k-3}` acted (the third entry).
    u_history_rad_s2: [f64; 3],
    /// Index of the input that acted over `[t_{k-1}, t_k]`: the delay in
    /// periods.
    applied: usize,
    last_torque_nm: f64,
}

impl FtcFtdo {
    /// At the project's sample period.
    pub fn new(config: FtcFtdoConfig, motor: &MotorParams) -> Result<Self, ConfigError> {
        Self::with_sample_period(config, motor, SAMPLE_PERIOD_S)
    }

    /// At another sample period, s.
    pub fn with_sample_period(
        config: FtcFtdoConfig,
        motor: &MotorParams,
        sample_period_s: f64,
    ) -> Result<Self, ConfigError> {
        positive("kp", config.kp)?;
        in_range("alpha", config.alpha, 1e-3, 1.0)?;
        positive("e0_rad_s", config.e0_rad_s)?;
        config.limit.validated()?;
        Ok(Self {
            config,
            j_kg_m2: positive("j_kg_m2", motor.j_kg_m2)?,
            power: SignedPower::new(config.alpha),
            ftdo: Ftdo::new(config.ftdo(), sample_period_s)?,
            u_history_rad_s2: [0.0; 3],
            applied: ActuationDelay::OneSample.periods(),
            last_torque_nm: 0.0,
        })
    }

    /// Its configuration.
    pub fn config(&self) -> FtcFtdoConfig {
        self.config
    }

    /// Its disturbance observer.
    pub fn ftdo(&self) -> &Ftdo {
        &self.ftdo
    }

    /// The feedback acceleration `kp e0 sig(e/e0)^alpha`, rad/s^2.
    fn finite_time_term(&self, error_rad_s: f64) -> f64 {
        let c = &self.config;
        c.kp * c.e0_rad_s * self.power.eval(error_rad_s / c.e0_rad_s)
    }

    /// Eq. 12 with the disturbance term entering as `compensation_sign * J
    /// r2`; the controller uses -1. Tests use +1 to show it fails.
    #[inline]
    fn law(&mut self, input: &SpeedLoopInput, compensation_sign: f64) -> f64 {
        let Some(input) = input.bounded() else {
            return self.last_torque_nm;
        };
        self.ftdo
            .update(input.omega_meas_rad_s, self.u_history_rad_s2[self.applied]);
        let e = input.omega_ref_rad_s - input.omega_meas_rad_s;
        let j = self.j_kg_m2;
        let accel = input.omega_ref_dot_rad_s2
            + self.finite_time_term(e)
            + compensation_sign * self.ftdo.r2_rad_s2();
        let te = self.config.limit.clamp(j * accel);
        push(&mut self.u_history_rad_s2, te / j);
        self.last_torque_nm = te;
        te
    }
}

/// Shifts `u` into a newest-first history.
#[inline]
pub(super) fn push(history: &mut [f64; 3], u: f64) {
    history.copy_within(0..2, 1);
    history[0] = u;
}

impl SpeedController for FtcFtdo {
    #[inline]
    fn step(&mut self, input: &SpeedLoopInput) -> f64 {
        self.law(input, -1.0)
    }

    fn coast_unpowered(&mut self) -> f64 {
        self.ftdo.predict(0.0);
        push(&mut self.u_history_rad_s2, 0.0);
        self.last_torque_nm
    }

    fn preset(&mut self, h: &Handover) {
        self.reset();
        let te = h.torque_ref_nm;
        if !(te.is_finite() && self.ftdo.preset(h.omega_meas_rad_s, h.disturbance_rad_s2)) {
            self.ftdo.reset();
            return;
        }
        let te = self.config.limit.clamp(te);
        self.u_history_rad_s2 = [te / self.j_kg_m2; 3];
        self.last_torque_nm = te;
    }

    fn reset(&mut self) {
        self.ftdo.reset();
        self.u_history_rad_s2 = [0.0; 3];
        self.last_torque_nm = 0.0;
    }

    fn set_actuation_delay(&mut self, delay: ActuationDelay) {
        self.applied = delay.periods();
    }

    fn name(&self) -> &'static str {
        "FTC+FTDO"
    }

    #[inline]
    fn disturbance_estimate_rad_s2(&self) -> Option<f64> {
        Some(self.ftdo.r2_rad_s2())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toy_plant::{run_scenario, ScenarioResult};
    use pmsm_core::units::rpm_to_rad_s;

    /// Wraps the law with a chosen sign of the `J r2` term.
    struct Signed(FtcFtdo, f64);

    impl SpeedController for Signed {
        fn step(&mut self, input: &SpeedLoopInput) -> f64 {
            self.0.law(input, self.1)
        }
        fn coast_unpowered(&mut self) -> f64 {
            self.0.coast_unpowered()
        }
        fn preset(&mut self, h: &super::super::Handover) {
            self.0.preset(h)
        }
        fn reset(&mut self) {
            self.0.reset()
        }
        fn name(&self) -> &'static str {
            "signed"
        }
    }

    fn scenario(sign: f64) -> (ScenarioResult, f64) {
        let m = MotorParams::PAPER_TABLE1;
        let mut c = Signed(FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap(), sign);
        let r = run_scenario(&mut c, m.j_kg_m2, rpm_to_rad_s(1000.0), 2.0);
        (r, c.0.ftdo.r2_rad_s2())
    }

    #[test]
    fn r2_sign_question_minus_j_r2_closes_the_loop() {
        let w_ref = rpm_to_rad_s(1000.0);
        let load_d = -2.0 / MotorParams::PAPER_TABLE1.j_kg_m2;
        // eq. 12 as written (-J r2) with r2 ~ +d: settles, rejects the load.
        let (good, r2_good) = scenario(-1.0);
        std::println!("good {good:?} r2 {r2_good}");
        assert!(good.final_band_rad_s < 0.005 * w_ref, "{good:?}");
        assert!(
            (r2_good - load_d).abs() < 0.02 * load_d.abs(),
            "r2 {r2_good} vs d {load_d}"
        );
        // The other sign (+J r2, as if r2 ~ -d) doubles the disturbance
        // instead of cancelling it: after the load step the speed runs away.
        let (bad, r2_bad) = scenario(1.0);
        std::println!("good {good:?}\nbad {bad:?} r2 {r2_bad}");
        assert!(
            bad.final_speed_rad_s < 0.5 * w_ref,
            "with +J r2 the loop should lose the load: {bad:?}"
        );
        // The FTDO itself still reports +d (its sign is the observer's, not
        // the controller's): the failure is the control law's.
        assert!(r2_bad < 0.0);
    }

    #[test]
    fn finite_time_term_matches_linear_at_e0() {
        let m = MotorParams::PAPER_TABLE1;
        let c = FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap();
        let cfg = c.config();
        let at_e0 = c.finite_time_term(cfg.e0_rad_s);
        assert!((at_e0 - cfg.kp * cfg.e0_rad_s).abs() < 1e-9);
        assert!((c.finite_time_term(-cfg.e0_rad_s) + at_e0).abs() < 1e-9);
        // Steeper than linear below e0 (finite-time), gentler above.
        assert!(c.finite_time_term(0.1) > cfg.kp * 0.1);
        assert!(c.finite_time_term(100.0) < cfg.kp * 100.0);
    }

    #[test]
    fn rejects_bad_config() {
        let m = MotorParams::PAPER_TABLE1;
        let good = FtcFtdoConfig::default();
        assert!(FtcFtdo::new(FtcFtdoConfig { alpha: 1.5, ..good }, &m).is_err());
        assert!(FtcFtdo::new(FtcFtdoConfig { alpha: 0.0, ..good }, &m).is_err());
        assert!(FtcFtdo::new(
            FtcFtdoConfig {
                e0_rad_s: 0.0,
                ..good
            },
            &m
        )
        .is_err());
        assert!(FtcFtdo::new(
            FtcFtdoConfig {
                lambda2: 0.5,
                ..good
            },
            &m
        )
        .is_err());
    }
}
