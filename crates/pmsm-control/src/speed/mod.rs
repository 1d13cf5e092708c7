//! Speed controllers: the torque reference from the speed error.
//!
//! One parametrisation for all of them (the paper gives its gains without
//! units; see docs/control.md): speeds and errors in mechanical rad/s, and
//! every gain normalised by the inertia J, so the controller designs an
//! acceleration and `Te* = J * (...)`. A proportional gain `kp` is then in
//! 1/s and is the bandwidth of the linear part (`de/dt = -kp e`), an
//! integral gain in 1/s^2, an observer pole in rad/s. Disturbances are
//! accelerations, rad/s^2, with the sign of eq. 8: `dw/dt = Te*/J + d`.

pub mod design;
mod ftc;
mod improved;
mod kind;
mod peso;
mod pi;

pub use ftc::{FtcFtdo, FtcFtdoConfig};
pub use improved::{FtcFtdoPlus, FtcFtdoPlusConfig, MAX_LEAD_SAMPLES};
pub use kind::{ControllerKind, SpeedGains, UnknownController};
pub use peso::{PEso, PEsoConfig};
pub use pi::{Pi, PiConfig};

use crate::delay::ActuationDelay;
use crate::error::{positive, ConfigError};
use crate::limits::{bound, MAX_ACCEL_RAD_S2, MAX_SPEED_RAD_S};

/// What a speed controller gets every sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedLoopInput {
    /// Speed reference w*, rad/s.
    pub omega_ref_rad_s: f64,
    /// Its time derivative dw*/dt, rad/s^2 (0 for a plain step).
    pub omega_ref_dot_rad_s2: f64,
    /// Measured (estimated) speed w, rad/s.
    pub omega_meas_rad_s: f64,
}

impl SpeedLoopInput {
    /// The input with every value clamped to the plausibility bounds, or
    /// `None` if any value is NaN or infinite.
    #[inline]
    pub(crate) fn bounded(&self) -> Option<SpeedLoopInput> {
        if !(self.omega_ref_rad_s.is_finite()
            && self.omega_ref_dot_rad_s2.is_finite()
            && self.omega_meas_rad_s.is_finite())
        {
            return None;
        }
        Some(SpeedLoopInput {
            omega_ref_rad_s: bound(self.omega_ref_rad_s, MAX_SPEED_RAD_S),
            omega_ref_dot_rad_s2: bound(self.omega_ref_dot_rad_s2, MAX_ACCEL_RAD_S2),
            omega_meas_rad_s: bound(self.omega_meas_rad_s, MAX_SPEED_RAD_S),
        })
    }
}

/// Where a controller taking over a running loop starts from
/// ([`SpeedController::preset`]): the state of the one it replaces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Handover {
    /// Measured (estimated) speed, rad/s.
    pub omega_meas_rad_s: f64,
    /// Speed reference of the last step, rad/s.
    pub omega_ref_rad_s: f64,
    /// The torque reference the drive is acting on, N m.
    pub torque_ref_nm: f64,
    /// The torque reference low-passed over a few ms, N m
    /// ([`crate::drive::STEADY_TORQUE_TIME_S`]): what holds the load at
    /// steady state, without the sample-to-sample ripple of the outgoing
    /// law.
    pub steady_torque_ref_nm: f64,
    /// The disturbance `d` in `dw/dt = Te*/J + d`, rad/s^2: the old
    /// controller's estimate, or `-Te*/J` (steady state) if it had none.
    pub disturbance_rad_s2: f64,
}

/// Symmetric torque limit shared by all speed controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimit {
    /// Largest `|Te*|`, N m.
    pub max_nm: f64,
}

impl TorqueLimit {
    /// The project-wide limit, 4.0 N m.
    pub const PROJECT: TorqueLimit = TorqueLimit { max_nm: 4.0 };

    pub(crate) fn validated(self) -> Result<Self, ConfigError> {
        positive("limit.max_nm", self.max_nm)?;
        Ok(self)
    }

    /// Clamp into `[-max, max]`; NaN gives 0.
    #[inline]
    pub fn clamp(&self, torque_nm: f64) -> f64 {
        if torque_nm.is_nan() {
            0.0
        } else {
            torque_nm.clamp(-self.max_nm, self.max_nm)
        }
    }
}

impl Default for TorqueLimit {
    fn default() -> Self {
        Self::PROJECT
    }
}

/// A speed controller run once per sample.
pub trait SpeedController {
    /// The torque reference Te*, N m, always within the limit. An input
    /// with a NaN or infinity changes no state and repeats the last output.
    fn step(&mut self, input: &SpeedLoopInput) -> f64;
    /// One period passed with the drive unpowered (no Command reached it:
    /// its gates were off) and without a measurement: the torque reference
    /// of the last step is held, observers predict across the period with
    /// no torque and no correction, and record none for the period.
    /// Returns the held torque reference, N m.
    fn coast_unpowered(&mut self) -> f64;
    /// Back to the start-up state.
    fn reset(&mut self);
    /// Take over a running loop without a bump: the state is set so that
    /// the next step, on the same speeds, asks for about
    /// `handover.torque_ref_nm` (observers start from the measured speed
    /// and the handed-over disturbance, an integrator from what holds the
    /// torque). Non-finite values leave the controller reset. No
    /// allocation.
    fn preset(&mut self, handover: &Handover);
    /// The drive's actuation delay, which observers fed with the torque
    /// reference must match (what acted over `[t_{k-1}, t_k]` is
    /// `u_{k-1-d}`). One sample unless told; a change takes effect at
    /// once, so set it before the first step. No-op for controllers
    /// without such an observer (PI).
    fn set_actuation_delay(&mut self, _delay: ActuationDelay) {}
    /// Its display name ("PI", "P+ESO", ...).
    fn name(&self) -> &'static str;
    /// The controller's estimate of `d` in `dw/dt = Te*/J + d`, rad/s^2.
    fn disturbance_estimate_rad_s2(&self) -> Option<f64> {
        None
    }
}

/// Any of the speed controllers, statically dispatched.
#[derive(Debug, Clone, PartialEq)]
pub enum AnySpeedController {
    /// The paper's PI.
    Pi(Pi),
    /// The paper's P+ESO.
    PEso(PEso),
    /// The paper's FTC+FTDO (eq. 12 + eq. 9).
    FtcFtdo(FtcFtdo),
    /// Our improved composite law (not the paper's).
    FtcFtdoPlus(FtcFtdoPlus),
}

impl SpeedController for AnySpeedController {
    #[inline]
    fn step(&mut self, input: &SpeedLoopInput) -> f64 {
        match self {
            AnySpeedController::Pi(c) => c.step(input),
            AnySpeedController::PEso(c) => c.step(input),
            AnySpeedController::FtcFtdo(c) => c.step(input),
            AnySpeedController::FtcFtdoPlus(c) => c.step(input),
        }
    }

    fn coast_unpowered(&mut self) -> f64 {
        match self {
            AnySpeedController::Pi(c) => c.coast_unpowered(),
            AnySpeedController::PEso(c) => c.coast_unpowered(),
            AnySpeedController::FtcFtdo(c) => c.coast_unpowered(),
            AnySpeedController::FtcFtdoPlus(c) => c.coast_unpowered(),
        }
    }

    fn preset(&mut self, handover: &Handover) {
        match self {
            AnySpeedController::Pi(c) => c.preset(handover),
            AnySpeedController::PEso(c) => c.preset(handover),
            AnySpeedController::FtcFtdo(c) => c.preset(handover),
            AnySpeedController::FtcFtdoPlus(c) => c.preset(handover),
        }
    }

    fn reset(&mut self) {
        match self {
            AnySpeedController::Pi(c) => c.reset(),
            AnySpeedController::PEso(c) => c.reset(),
            AnySpeedController::FtcFtdo(c) => c.reset(),
            AnySpeedController::FtcFtdoPlus(c) => c.reset(),
        }
    }

    fn set_actuation_delay(&mut self, delay: ActuationDelay) {
        match self {
            AnySpeedController::Pi(c) => c.set_actuation_delay(delay),
            AnySpeedController::PEso(c) => c.set_actuation_delay(delay),
            AnySpeedController::FtcFtdo(c) => c.set_actuation_delay(delay),
            AnySpeedController::FtcFtdoPlus(c) => c.set_actuation_delay(delay),
        }
    }

    fn name(&self) -> &'static str {
        match self {
            AnySpeedController::Pi(c) => c.name(),
            AnySpeedController::PEso(c) => c.name(),
            AnySpeedController::FtcFtdo(c) => c.name(),
            AnySpeedController::FtcFtdoPlus(c) => c.name(),
        }
    }

    #[inline]
    fn disturbance_estimate_rad_s2(&self) -> Option<f64> {
        match self {
            AnySpeedController::Pi(c) => c.disturbance_estimate_rad_s2(),
            AnySpeedController::PEso(c) => c.disturbance_estimate_rad_s2(),
            AnySpeedController::FtcFtdo(c) => c.disturbance_estimate_rad_s2(),
            AnySpeedController::FtcFtdoPlus(c) => c.disturbance_estimate_rad_s2(),
        }
    }
}

impl AnySpeedController {
    /// Which controller this is.
    pub fn kind(&self) -> ControllerKind {
        match self {
            AnySpeedController::Pi(_) => ControllerKind::Pi,
            AnySpeedController::PEso(_) => ControllerKind::PEso,
            AnySpeedController::FtcFtdo(_) => ControllerKind::FtcFtdo,
            AnySpeedController::FtcFtdoPlus(_) => ControllerKind::FtcFtdoPlus,
        }
    }

    /// The torque limit of the wrapped controller.
    pub fn limit(&self) -> TorqueLimit {
        match self {
            AnySpeedController::Pi(c) => c.config().limit,
            AnySpeedController::PEso(c) => c.config().limit,
            AnySpeedController::FtcFtdo(c) => c.config().limit,
            AnySpeedController::FtcFtdoPlus(c) => c.config().limit,
        }
    }
}

impl From<Pi> for AnySpeedController {
    fn from(c: Pi) -> Self {
        AnySpeedController::Pi(c)
    }
}

impl From<PEso> for AnySpeedController {
    fn from(c: PEso) -> Self {
        AnySpeedController::PEso(c)
    }
}

impl From<FtcFtdoPlus> for AnySpeedController {
    fn from(c: FtcFtdoPlus) -> Self {
        AnySpeedController::FtcFtdoPlus(c)
    }
}

impl From<FtcFtdo> for AnySpeedController {
    fn from(c: FtcFtdo) -> Self {
        AnySpeedController::FtcFtdo(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toy_plant::{run_scenario, run_scenario_with_delay};
    use pmsm_core::units::rpm_to_rad_s;
    use pmsm_core::MotorParams;

    /// Each controller alone on `J dw/dt = Te - TL`: 0 -> 1000 rpm, 2 N m at
    /// 0.3 s. It must settle, hold the torque limit and recover the load.
    fn assert_scenario(mut ctrl: AnySpeedController) {
        let m = MotorParams::PAPER_TABLE1;
        let w_ref = rpm_to_rad_s(1000.0);
        let r = run_scenario(&mut ctrl, m.j_kg_m2, w_ref, 2.0);
        let name = ctrl.name();
        std::println!("{name}: {r:?}");
        assert!(r.max_abs_torque_nm <= 4.0 + 1e-12, "{name}: {r:?}");
        assert!(
            (r.speed_at_load_rad_s - w_ref).abs() < 0.01 * w_ref,
            "{name} settles: {r:?}"
        );
        assert!(
            r.min_speed_after_load_rad_s < w_ref - 0.1,
            "{name}: the load must be felt: {r:?}"
        );
        assert!(r.final_band_rad_s < 0.005 * w_ref, "{name} recovers: {r:?}");
    }

    #[test]
    fn every_controller_told_of_two_samples_of_delay_handles_them() {
        let m = MotorParams::PAPER_TABLE1;
        let w_ref = rpm_to_rad_s(1000.0);
        let ctrls: [AnySpeedController; 4] = [
            Pi::new(PiConfig::default(), &m).unwrap().into(),
            PEso::new(PEsoConfig::default(), &m).unwrap().into(),
            FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap().into(),
            FtcFtdoPlus::new(FtcFtdoPlusConfig::default(), &m)
                .unwrap()
                .into(),
        ];
        for mut ctrl in ctrls {
            ctrl.set_actuation_delay(ActuationDelay::TwoSample);
            let r = run_scenario_with_delay(&mut ctrl, m.j_kg_m2, w_ref, 2.0, 2);
            let name = ctrl.name();
            std::println!("{name} (two samples): {r:?}");
            assert!(r.max_abs_torque_nm <= 4.0 + 1e-12, "{name}: {r:?}");
            assert!(
                (r.speed_at_load_rad_s - w_ref).abs() < 0.01 * w_ref,
                "{name} settles: {r:?}"
            );
            assert!(r.final_band_rad_s < 0.005 * w_ref, "{name} recovers: {r:?}");
            // The observers see the 2 N m load as d = -TL/J, with no
            // share of the delay mistaken for a disturbance.
            if let Some(d) = ctrl.disturbance_estimate_rad_s2() {
                let want = -2.0 / m.j_kg_m2;
                assert!((d - want).abs() < 1e-3 * want.abs(), "{name}: d {d}");
            }
        }
    }

    #[test]
    fn pi_reaches_the_reference_and_rejects_the_load() {
        let m = MotorParams::PAPER_TABLE1;
        assert_scenario(Pi::new(PiConfig::default(), &m).unwrap().into());
    }

    #[test]
    fn peso_reaches_the_reference_and_rejects_the_load() {
        let m = MotorParams::PAPER_TABLE1;
        assert_scenario(PEso::new(PEsoConfig::default(), &m).unwrap().into());
    }

    #[test]
    fn ftc_ftdo_reaches_the_reference_and_rejects_the_load() {
        let m = MotorParams::PAPER_TABLE1;
        assert_scenario(FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap().into());
    }

    #[test]
    fn non_finite_input_changes_nothing() {
        let m = MotorParams::PAPER_TABLE1;
        let ctrls: [AnySpeedController; 3] = [
            Pi::new(PiConfig::default(), &m).unwrap().into(),
            PEso::new(PEsoConfig::default(), &m).unwrap().into(),
            FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap().into(),
        ];
        for mut c in ctrls {
            let good = SpeedLoopInput {
                omega_ref_rad_s: 100.0,
                omega_ref_dot_rad_s2: 0.0,
                omega_meas_rad_s: 90.0,
            };
            let first = c.step(&good);
            let snapshot = c.clone();
            let bad = SpeedLoopInput {
                omega_meas_rad_s: f64::NAN,
                ..good
            };
            assert_eq!(c.step(&bad), first, "{}", c.name());
            assert_eq!(c, snapshot, "{}", c.name());
        }
    }

    #[test]
    fn names_and_disturbance_estimates() {
        let m = MotorParams::PAPER_TABLE1;
        let pi: AnySpeedController = Pi::new(PiConfig::default(), &m).unwrap().into();
        let peso: AnySpeedController = PEso::new(PEsoConfig::default(), &m).unwrap().into();
        let ftc: AnySpeedController = FtcFtdo::new(FtcFtdoConfig::default(), &m).unwrap().into();
        assert_eq!(pi.name(), "PI");
        assert_eq!(peso.name(), "P+ESO");
        assert_eq!(ftc.name(), "FTC+FTDO");
        assert!(pi.disturbance_estimate_rad_s2().is_none());
        assert!(peso.disturbance_estimate_rad_s2().is_some());
        assert!(ftc.disturbance_estimate_rad_s2().is_some());
        assert_eq!(ftc.limit(), TorqueLimit::PROJECT);
    }
}
