//! Everything the controller side runs per sample, at 20 kHz.
//!
//! Order within one step at `t_k`:
//! 1. speed estimate from the encoder angle (feed-forward: the torque
//!    reference whose vector acted over `[t_{k-1}, t_k]`, `Te*_{k-2} / J`
//!    with one sample of delay, `Te*_{k-3} / J` with two);
//! 2. speed controller -> torque reference `Te*_k` (limited);
//! 3. DTC on the sample with `Te*_k` -> vector `v_k`.
//!
//! A period without a sample keeps every fixed-step state on the drive's
//! clock: a lost sample is stepped on the model's prediction of it
//! ([`DriveController::step_on_model`]), a period in which the drive's
//! gates were off (no Command reached it) is coasted unpowered
//! ([`DriveController::coast_unpowered`]). When the loop does which is its
//! recovery policy (`pmsm_rt::policy`).

use crate::delay::ActuationDelay;
use crate::dtc::{Dtc, DtcConfig};
use crate::error::{positive, ConfigError, InputError};
use crate::limits::{wrap_angle_exact, MAX_CURRENT_A, MAX_DC_BUS_V};
use crate::speed::{AnySpeedController, Handover, SpeedController, SpeedLoopInput};
use crate::speed_est::SpeedEstimator;
use pmsm_core::{
    AlphaBeta, MotorParams, PhaseCurrents, SensorSample, VoltageVector, SAMPLE_PERIOD_S,
};

/// Configuration of the per-sample controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveConfig {
    /// Motor parameters the observers and the torque estimate use.
    pub motor: MotorParams,
    /// DTC settings: hysteresis bands, flux reference, delay compensation.
    pub dtc: DtcConfig,
    /// Bandwidth of the angle-tracking speed observer, rad/s.
    pub speed_estimator_bandwidth_rad_s: f64,
    /// Feed the torque reference forward into the speed observer.
    pub speed_estimator_torque_feedforward: bool,
    /// Control period, s.
    pub sample_period_s: f64,
    /// When a decision reaches the motor; the DTC, the speed estimator and
    /// the speed controller's observers all follow it, and so do the
    /// runners that schedule the vectors (pmsm-experiment, pmsm-rt).
    pub actuation_delay: ActuationDelay,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            motor: MotorParams::PAPER_TABLE1,
            dtc: DtcConfig::default(),
            speed_estimator_bandwidth_rad_s: crate::speed::design::SPEED_ESTIMATOR_BANDWIDTH_RAD_S,
            speed_estimator_torque_feedforward: true,
            sample_period_s: SAMPLE_PERIOD_S,
            actuation_delay: ActuationDelay::OneSample,
        }
    }
}

impl DriveConfig {
    /// The defaults for `delay`, with the DTC's delay compensation as
    /// measured best for it ([`ActuationDelay::default_delay_compensation`]).
    pub fn for_actuation_delay(delay: ActuationDelay) -> DriveConfig {
        let d = DriveConfig::default();
        DriveConfig {
            actuation_delay: delay,
            dtc: DtcConfig {
                delay_compensation: delay.default_delay_compensation(),
                ..d.dtc
            },
            ..d
        }
    }
}

/// Speed set-point for one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedReference {
    /// Speed reference w*, mechanical rad/s.
    pub omega_ref_rad_s: f64,
    /// Its time derivative dw*/dt, rad/s^2 (fed forward; 0 for a step).
    pub omega_ref_dot_rad_s2: f64,
}

/// What one sample produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveOutput {
    /// Vector to apply during `[t_{k+1}, t_{k+2}]` (`[t_{k+2}, t_{k+3}]`
    /// with [`ActuationDelay::TwoSample`]).
    pub vector: VoltageVector,
    /// Torque reference Te* of the speed controller, N m.
    pub torque_ref_nm: f64,
    /// Estimated electromagnetic torque Te, N m.
    pub torque_est_nm: f64,
    /// Estimated stator-flux magnitude |psi_s|, Wb.
    pub flux_est_wb: f64,
    /// Flux reference |psi_s|*, Wb.
    pub flux_ref_wb: f64,
    /// Estimated mechanical speed, rad/s.
    pub omega_est_rad_s: f64,
    /// The speed controller's estimate of `d`, rad/s^2; NaN if it has none.
    pub disturbance_est_rad_s2: f64,
    /// Sector (1..=6) of the estimated stator flux.
    pub sector: u8,
}

/// Time constant of the torque-reference low-pass a switched-in speed
/// controller gets as the steady-state torque, s: long against the
/// sample-to-sample ripple of the FTC laws (up to 0.3 N m), short against a
/// load change.
pub const STEADY_TORQUE_TIME_S: f64 = 2e-3;

/// The controller side of the drive.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveController {
    config: DriveConfig,
    dtc: Dtc,
    speed_estimator: SpeedEstimator,
    speed: AnySpeedController,
    /// `[Te*_{k-1}, Te*_{k-2}, Te*_{k-3}]`: entry `d` (the delay in
    /// periods) acted over `[t_{k-1}, t_k]`.
    torque_ref_history_nm: [f64; 3],
    last_output: DriveOutput,
    /// Bus voltage of the last accepted sample (coasting integrates with it).
    last_dc_bus_v: f64,
    /// Stator current of the last sample (measured or predicted), A: where
    /// [`DriveController::step_on_model`] predicts the next one from.
    last_i_ab: AlphaBeta,
    /// The step running is on a predicted sample (`step_on_model`).
    predicting: bool,
    /// The speed reference of the last step, rad/s (a switched-in speed
    /// controller starts from it).
    last_omega_ref_rad_s: f64,
    /// Te* low-passed over [`STEADY_TORQUE_TIME_S`], N m: handed to a
    /// switched-in controller as what holds the load.
    steady_torque_ref_nm: f64,
    /// That low-pass's weight of a new sample.
    steady_torque_weight: f64,
    rejected_samples: u64,
    coasted_periods: u64,
    steps_on_model: u64,
}

impl DriveController {
    /// A controller with `config`'s DTC and speed estimator around `speed`;
    /// refuses settings the DTC or estimator cannot run with.
    pub fn new(config: DriveConfig, speed: AnySpeedController) -> Result<Self, ConfigError> {
        let h = positive("sample_period_s", config.sample_period_s)?;
        positive("j_kg_m2", config.motor.j_kg_m2)?;
        let dtc = Dtc::with_actuation_delay(config.dtc, &config.motor, h, config.actuation_delay)?;
        let speed_estimator = SpeedEstimator::new(
            config.speed_estimator_bandwidth_rad_s,
            h,
            config.speed_estimator_torque_feedforward,
        )?;
        let mut this = Self {
            config,
            dtc,
            speed_estimator,
            speed,
            torque_ref_history_nm: [0.0; 3],
            last_output: Self::idle_output(&config),
            last_dc_bus_v: 0.0,
            last_i_ab: AlphaBeta::default(),
            predicting: false,
            last_omega_ref_rad_s: 0.0,
            steady_torque_ref_nm: 0.0,
            steady_torque_weight: -libm::expm1(-h / STEADY_TORQUE_TIME_S),
            rejected_samples: 0,
            coasted_periods: 0,
            steps_on_model: 0,
        };
        this.speed.set_actuation_delay(config.actuation_delay);
        this.speed.reset();
        Ok(this)
    }

    fn idle_output(config: &DriveConfig) -> DriveOutput {
        DriveOutput {
            vector: VoltageVector::V0,
            torque_ref_nm: 0.0,
            torque_est_nm: 0.0,
            flux_est_wb: 0.0,
            flux_ref_wb: config.motor.psi_r_wb,
            omega_est_rad_s: 0.0,
            disturbance_est_rad_s2: f64::NAN,
            sector: 1,
        }
    }

    /// One sample. Refuses (with no state change) a sample or reference
    /// with a NaN or infinity; finite values are bounded to plausible
    /// ranges (currents +-1 kA, bus 0..2 kV, any angle wrapped exactly).
    #[inline]
    pub fn try_step(
        &mut self,
        sample: &SensorSample,
        reference: &SpeedReference,
    ) -> Result<DriveOutput, InputError> {
        // One test for the usual all-finite sample; the field named only
        // when one is not.
        let all_finite = sample.i_a_a.is_finite()
            & sample.i_b_a.is_finite()
            & sample.theta_m_rad.is_finite()
            & sample.dc_bus_v.is_finite()
            & reference.omega_ref_rad_s.is_finite()
            & reference.omega_ref_dot_rad_s2.is_finite();
        if !all_finite {
            let checks = [
                (sample.i_a_a, "i_a_a"),
                (sample.i_b_a, "i_b_a"),
                (sample.theta_m_rad, "theta_m_rad"),
                (sample.dc_bus_v, "dc_bus_v"),
                (reference.omega_ref_rad_s, "omega_ref_rad_s"),
                (reference.omega_ref_dot_rad_s2, "omega_ref_dot_rad_s2"),
            ];
            let field = checks
                .iter()
                .find(|(x, _)| !x.is_finite())
                .map_or("sample", |(_, field)| *field);
            return Err(InputError::NotFinite { field });
        }
        let m = self.config.motor;
        let np = m.np();
        // Finite here: a clamp is the bound.
        let i_ab = PhaseCurrents::from_two(
            sample.i_a_a.clamp(-MAX_CURRENT_A, MAX_CURRENT_A),
            sample.i_b_a.clamp(-MAX_CURRENT_A, MAX_CURRENT_A),
        )
        .to_alpha_beta();
        let dc_bus_v = sample.dc_bus_v.clamp(0.0, MAX_DC_BUS_V);
        let theta_m = wrap_angle_exact(sample.theta_m_rad);
        let theta_e = wrap_angle_exact(np * theta_m);

        let accel_ff = self.applied_torque_ref_nm() / m.j_kg_m2;
        let omega_est_rad_s = if self.predicting {
            self.speed_estimator.step_predicted(theta_m, accel_ff)
        } else {
            self.speed_estimator.step(theta_m, accel_ff)
        };
        let torque_ref_nm = self.speed.step(&SpeedLoopInput {
            omega_ref_rad_s: reference.omega_ref_rad_s,
            omega_ref_dot_rad_s2: reference.omega_ref_dot_rad_s2,
            omega_meas_rad_s: omega_est_rad_s,
        });
        let dtc = self
            .dtc
            .step(i_ab, theta_e, np * omega_est_rad_s, dc_bus_v, torque_ref_nm);
        self.push_torque_ref(torque_ref_nm);
        self.steady_torque_ref_nm +=
            self.steady_torque_weight * (torque_ref_nm - self.steady_torque_ref_nm);
        self.last_dc_bus_v = dc_bus_v;
        self.last_i_ab = i_ab;
        self.last_omega_ref_rad_s = reference.omega_ref_rad_s;
        let out = DriveOutput {
            vector: dtc.vector,
            torque_ref_nm,
            torque_est_nm: dtc.torque_est_nm,
            flux_est_wb: dtc.flux_est_wb,
            flux_ref_wb: dtc.flux_ref_wb,
            omega_est_rad_s,
            disturbance_est_rad_s2: self.speed.disturbance_estimate_rad_s2().unwrap_or(f64::NAN),
            sector: dtc.sector,
        };
        self.last_output = out;
        Ok(out)
    }

    /// The torque reference whose vector acted over `[t_{k-1}, t_k]`.
    #[inline]
    fn applied_torque_ref_nm(&self) -> f64 {
        self.torque_ref_history_nm[self.config.actuation_delay.periods()]
    }

    #[inline]
    fn push_torque_ref(&mut self, torque_ref_nm: f64) {
        self.torque_ref_history_nm.copy_within(0..2, 1);
        self.torque_ref_history_nm[0] = torque_ref_nm;
    }

    /// One sample, always answering: a refused sample (see
    /// [`Self::try_step`]) commands the safe zero vector V0 for this period,
    /// records it as applied (the flux observer must know) and is counted.
    pub fn step(&mut self, sample: &SensorSample, reference: &SpeedReference) -> DriveOutput {
        match self.try_step(sample, reference) {
            Ok(out) => out,
            Err(_) => {
                self.rejected_samples = self.rejected_samples.saturating_add(1);
                self.dtc.commit(VoltageVector::V0);
                DriveOutput {
                    vector: VoltageVector::V0,
                    ..self.last_output
                }
            }
        }
    }

    /// Tells the controller which vector the Command that should carry the
    /// last decision really carried, before the step of sample k:
    /// Command k with one sample of delay (the drive applies it during
    /// `[t_k, t_{k+1}]`), Command k+1 with two. Needed when the loop sent
    /// something else than the last output (V0 after a gap, or enable = 0
    /// while disabled, which the drive answers with its gates off): the flux
    /// observer integrates, and the switching table
    /// starts from, what the motor got. When it equals the last output this
    /// changes nothing.
    pub fn record_sent(&mut self, sent: VoltageVector) {
        self.dtc.record_sent(sent);
    }

    /// Period k passed without a Command, so the drive let its vector
    /// expire and put its gates off: every fixed-step state advances by
    /// one period without a sample and without torque. The speed estimator
    /// predicts without the torque feed-forward, the speed controller's
    /// observer predicts with none (it still holds its reference), the flux
    /// observer integrates the vector that acted over `[t_{k-1}, t_k]` with
    /// the last current, V0 enters the vector history and zero the torque
    /// history. No allocation.
    pub fn coast_unpowered(&mut self) {
        let omega_est_rad_s = self.speed_estimator.predict(0.0);
        let torque_ref_nm = self.speed.coast_unpowered();
        self.dtc.coast(VoltageVector::V0, self.last_dc_bus_v);
        self.push_torque_ref(0.0);
        self.coasted_periods = self.coasted_periods.saturating_add(1);
        self.last_output = DriveOutput {
            vector: VoltageVector::V0,
            torque_ref_nm,
            flux_est_wb: self.dtc.observer().magnitude_wb(),
            omega_est_rad_s,
            disturbance_est_rad_s2: self.speed.disturbance_estimate_rad_s2().unwrap_or(f64::NAN),
            ..self.last_output
        };
    }

    /// Period k's sample was lost, but the drive got Command k (`sent`):
    /// decide on the motor model's prediction of the sample instead of
    /// leaving the drive without a decision. The angle is the speed
    /// estimator's own prediction (so it corrects nothing), the current is
    /// the last one advanced one period by the stator equation
    /// `Ls di/dt = u - Rs i - j w_e psi_r e^(j theta_e)` under the vector
    /// that acted over `[t_{k-1}, t_k]`, and the step then runs as usual
    /// (the flux observer integrates what acted). Counted
    /// ([`Self::steps_on_model`]). A prediction is only as good as the model and the last
    /// sample: the caller bounds how many it chains (`max_coast` in the
    /// loop) before a resync. No allocation.
    pub fn step_on_model(
        &mut self,
        sent: VoltageVector,
        reference: &SpeedReference,
    ) -> DriveOutput {
        let m = self.config.motor;
        let h = self.config.sample_period_s;
        let np = m.np();
        self.record_sent(sent);
        let omega_m = self.speed_estimator.omega_rad_s();
        let theta_m = self.speed_estimator.angle_rad() + omega_m * h;
        // Back-EMF at the middle of the period.
        let theta_e_mid = np * (self.speed_estimator.angle_rad() + 0.5 * omega_m * h);
        let (s, c) = crate::trig::sincos(theta_e_mid);
        let back_emf = AlphaBeta::new(-s, c) * (np * omega_m * m.psi_r_wb);
        let u = self
            .dtc
            .applied_last_period()
            .alpha_beta_v(self.last_dc_bus_v);
        let i = self.last_i_ab;
        let i_next = i + (u - i * m.rs_ohm - back_emf) * (h / m.ls_h);
        let (i_a_a, i_b_a, _) = pmsm_core::frames::inverse_clarke(i_next);
        let sample = SensorSample {
            i_a_a,
            i_b_a,
            theta_m_rad: theta_m,
            dc_bus_v: self.last_dc_bus_v,
        };
        self.steps_on_model = self.steps_on_model.saturating_add(1);
        self.predicting = true;
        let out = self.step(&sample, reference);
        self.predicting = false;
        out
    }

    /// After the drive had its gates off (a missed period past the vector's
    /// lifetime): the voltage model did not see the diodes' voltage, so the
    /// flux observer restarts from the current model on the next sample
    /// (exact with the encoder), and the DTC's comparators and vector
    /// history with it; the speed estimator and speed controller go on.
    pub fn restart_dtc(&mut self) {
        self.dtc.reset();
    }

    /// After a long spell with the gates off that was coasted through: the
    /// flux observer restarts as in [`Self::restart_dtc`] and the speed
    /// estimator re-anchors on the next angle, keeping the last measured
    /// speed (its prediction over the spell may be off by more than the
    /// angle can correct); the speed controller keeps its state (its
    /// disturbance estimate is still the load's). No allocation.
    pub fn restart_observers(&mut self) {
        self.restart_dtc();
        self.speed_estimator.reanchor();
    }

    /// Restart after a gap too long to coast through, or after a spell in
    /// the safe state, while the rotor may still be turning: the flux
    /// observer starts again from the current model (exact with the encoder)
    /// and the speed controller from scratch on the next sample (its
    /// observers initialise from it), while the speed estimator keeps its
    /// speed and re-anchors on the next angle. A bumpless restart, where
    /// [`DriveController::reset`] would restart the speed estimate at rest.
    /// Counters are kept. No allocation.
    pub fn resync(&mut self) {
        self.restart_observers();
        self.speed.reset();
        self.torque_ref_history_nm = [0.0; 3];
        self.steady_torque_ref_nm = 0.0;
        self.last_output = DriveOutput {
            omega_est_rad_s: self.speed_estimator.omega_rad_s(),
            ..Self::idle_output(&self.config)
        };
    }

    /// Back to the state after construction.
    pub fn reset(&mut self) {
        self.dtc.reset();
        self.speed_estimator.reset();
        self.speed.reset();
        self.torque_ref_history_nm = [0.0; 3];
        self.steady_torque_ref_nm = 0.0;
        self.last_output = Self::idle_output(&self.config);
        self.last_dc_bus_v = 0.0;
        self.last_i_ab = AlphaBeta::default();
        self.last_omega_ref_rad_s = 0.0;
        self.rejected_samples = 0;
        self.coasted_periods = 0;
        self.steps_on_model = 0;
    }

    /// Its settings.
    pub fn config(&self) -> &DriveConfig {
        &self.config
    }

    /// Replaces the speed controller without a bump: `next` takes the
    /// drive's actuation delay and is preset ([`SpeedController::preset`])
    /// from the running state, the torque reference of the last step, its
    /// low-passed value and the running controller's disturbance estimate
    /// (`-Te*/J`, the steady state, if it has none). Returns the controller
    /// it replaced. No allocation.
    pub fn switch_speed_controller(&mut self, mut next: AnySpeedController) -> AnySpeedController {
        next.set_actuation_delay(self.config.actuation_delay);
        let torque_ref_nm = self.last_output.torque_ref_nm;
        let handover = Handover {
            omega_meas_rad_s: self.speed_estimator.omega_rad_s(),
            omega_ref_rad_s: self.last_omega_ref_rad_s,
            torque_ref_nm,
            steady_torque_ref_nm: self.steady_torque_ref_nm,
            disturbance_rad_s2: self
                .speed
                .disturbance_estimate_rad_s2()
                .unwrap_or(-torque_ref_nm / self.config.motor.j_kg_m2),
        };
        next.preset(&handover);
        core::mem::replace(&mut self.speed, next)
    }

    /// The speed controller running.
    pub fn speed_controller(&self) -> &AnySpeedController {
        &self.speed
    }

    /// The DTC (flux observer, comparators, switching table).
    pub fn dtc(&self) -> &Dtc {
        &self.dtc
    }

    /// The speed and angle estimator.
    pub fn speed_estimator(&self) -> &SpeedEstimator {
        &self.speed_estimator
    }

    /// Periods coasted unpowered since construction or reset.
    pub fn coasted_periods(&self) -> u64 {
        self.coasted_periods
    }

    /// Steps on the model's prediction of a lost sample since construction
    /// or reset.
    pub fn steps_on_model(&self) -> u64 {
        self.steps_on_model
    }

    /// What the last step, step on the model or unpowered coast produced.
    pub fn last_output(&self) -> &DriveOutput {
        &self.last_output
    }

    /// Samples refused by [`Self::step`] since construction or reset.
    pub fn rejected_samples(&self) -> u64 {
        self.rejected_samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::speed::{FtcFtdo, FtcFtdoConfig, Pi, PiConfig};

    fn drive() -> DriveController {
        let cfg = DriveConfig::default();
        let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).unwrap();
        DriveController::new(cfg, speed.into()).unwrap()
    }

    fn sample(theta: f64) -> SensorSample {
        SensorSample {
            i_a_a: 0.0,
            i_b_a: 0.0,
            theta_m_rad: theta,
            dc_bus_v: 311.0,
        }
    }

    /// Feeds a rotor turning at `omega` rad/s for `n` periods from `theta0`.
    fn spin(d: &mut DriveController, theta0: f64, omega: f64, n: usize) -> f64 {
        let h = d.config().sample_period_s;
        let r = SpeedReference {
            omega_ref_rad_s: omega,
            omega_ref_dot_rad_s2: 0.0,
        };
        let mut theta = theta0;
        for _ in 0..n {
            d.step(&sample(crate::pmsm_core::units::wrap_angle_rad(theta)), &r);
            theta += omega * h;
        }
        theta
    }

    #[test]
    fn resync_keeps_the_speed_estimate_and_restarts_at_the_next_angle() {
        let omega = 100.0;
        let mut d = drive();
        let theta = spin(&mut d, 0.0, omega, 2000);
        let before = d.speed_estimator().omega_rad_s();
        assert!((before - omega).abs() < 1.0, "estimator tracks: {before}");
        // A 10 ms gap: the rotor went on turning, the controller resyncs.
        let h = d.config().sample_period_s;
        let after_gap = theta + omega * 200.0 * h;
        d.resync();
        assert_eq!(d.speed_estimator().omega_rad_s(), before);
        // The first angle after the gap anchors the estimate: no kick.
        spin(&mut d, after_gap, omega, 1);
        let first = d.speed_estimator().omega_rad_s();
        assert!((first - omega).abs() < 1.0, "bumpless: {first}");
        // A reset, by contrast, restarts the estimate at rest.
        d.reset();
        spin(&mut d, after_gap, omega, 1);
        assert_eq!(d.speed_estimator().omega_rad_s(), 0.0);
    }

    #[test]
    fn an_unpowered_period_predicts_no_torque_and_holds_the_reference() {
        // At rest, asked for 1000 rad/s: the controller demands full torque.
        let mut d = drive();
        spin(&mut d, 0.0, 0.0, 4);
        let r = SpeedReference {
            omega_ref_rad_s: 1000.0,
            omega_ref_dot_rad_s2: 0.0,
        };
        let out = d.step(&sample(0.0), &r);
        assert!(out.torque_ref_nm > 3.9);
        for _ in 0..20 {
            d.coast_unpowered();
        }
        // With the torque feed-forward the estimate would have gained about
        // 4 N m / J * 1 ms; no torque acted.
        let w = d.speed_estimator().omega_rad_s();
        assert!(w.abs() < 0.5, "no torque acted: {w}");
        assert_eq!(d.coasted_periods(), 20);
        assert_eq!(d.steps_on_model(), 0);
        // The speed controller still holds its reference.
        assert_eq!(d.last_output().torque_ref_nm, out.torque_ref_nm);
        assert_eq!(d.last_output().vector, VoltageVector::V0);
    }

    #[test]
    fn first_step_asks_for_torque_towards_the_reference() {
        let mut d = drive();
        let out = d.step(
            &sample(0.0),
            &SpeedReference {
                omega_ref_rad_s: 100.0,
                omega_ref_dot_rad_s2: 0.0,
            },
        );
        assert!(out.torque_ref_nm > 0.0 && out.torque_ref_nm <= 4.0);
        assert_eq!(out.vector, VoltageVector::V2); // sector 1, flux up, torque up
        assert!(out.disturbance_est_rad_s2.is_finite());
        assert!((out.flux_ref_wb - d.dtc().flux_reference_wb(out.torque_ref_nm)).abs() < 1e-15);
    }

    #[test]
    fn refused_sample_changes_nothing_in_try_step_and_gives_v0_in_step() {
        let mut d = drive();
        let r = SpeedReference {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
        };
        d.step(&sample(0.0), &r);
        let snapshot = d.clone();
        let bad = SensorSample {
            i_a_a: f64::NAN,
            ..sample(0.0)
        };
        assert_eq!(
            d.try_step(&bad, &r),
            Err(InputError::NotFinite { field: "i_a_a" })
        );
        assert_eq!(d, snapshot);
        let out = d.step(&bad, &r);
        assert_eq!(out.vector, VoltageVector::V0);
        assert_eq!(d.rejected_samples(), 1);
        assert_eq!(d.dtc().last_vector(), VoltageVector::V0);
        d.reset();
        assert_eq!(d.rejected_samples(), 0);
    }

    #[test]
    fn coast_unpowered_advances_every_state_by_one_period() {
        let mut d = drive();
        let r = SpeedReference {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
        };
        // A rotor turning at 50 rad/s, seen for a while.
        let h = d.config().sample_period_s;
        for k in 0..400 {
            d.step(&sample(50.0 * h * k as f64), &r);
        }
        let before = d.clone();
        let psi_before = d.dtc().observer().flux_wb();
        d.coast_unpowered();
        let est = d.speed_estimator();
        let moved = est.angle_rad() - before.speed_estimator().angle_rad();
        let want = before.speed_estimator().omega_rad_s() * h;
        assert!(
            (moved - want).abs() < 0.1 * want,
            "moved {moved}, want {want}"
        );
        // The vector history shifted in V0.
        assert_eq!(d.dtc().last_vector(), VoltageVector::V0);
        // The flux integrated the vector on the motor over [t_{k-1}, t_k].
        assert_ne!(d.dtc().observer().flux_wb(), psi_before);
        // The speed controller held its torque.
        assert_eq!(
            d.last_output().torque_ref_nm,
            before.last_output().torque_ref_nm
        );
        assert_eq!(d.coasted_periods(), 1);
        // A step on the model is counted apart.
        let out = d.step_on_model(VoltageVector::V0, &r);
        assert!(out.torque_ref_nm.is_finite());
        assert_eq!((d.coasted_periods(), d.steps_on_model()), (1, 1));
        // Stepping again keeps going, and a reset forgets the counts.
        let out = d.step(&sample(50.0 * h * 402.0), &r);
        assert!(out.torque_ref_nm.is_finite());
        d.reset();
        assert_eq!((d.coasted_periods(), d.steps_on_model()), (0, 0));
    }

    #[test]
    fn record_sent_of_the_last_output_changes_nothing() {
        let mut a = drive();
        let r = SpeedReference {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
        };
        let out = a.step(&sample(0.0), &r);
        let b = a.clone();
        a.record_sent(out.vector);
        assert_eq!(a, b);
        a.record_sent(VoltageVector::V0);
        assert_eq!(a.dtc().last_vector(), VoltageVector::V0);
    }

    #[test]
    fn two_sample_feedforward_uses_the_torque_reference_three_samples_old() {
        // The drive's speed estimate equals an estimator fed Te*_{k-3}/J by
        // hand, step by step; fed Te*_{k-2} it would differ.
        let cfg = DriveConfig::for_actuation_delay(ActuationDelay::TwoSample);
        assert_eq!(
            cfg.dtc.delay_compensation,
            ActuationDelay::TwoSample.default_delay_compensation()
        );
        let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).unwrap();
        let mut d = DriveController::new(cfg, speed.into()).unwrap();
        assert_eq!(d.dtc().actuation_delay(), ActuationDelay::TwoSample);
        let h = cfg.sample_period_s;
        let j = cfg.motor.j_kg_m2;
        let mut by_hand =
            SpeedEstimator::new(cfg.speed_estimator_bandwidth_rad_s, h, true).unwrap();
        let mut wrong = by_hand.clone();
        let r = SpeedReference {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
        };
        let mut torque = [0.0f64; 3]; // [Te*_{k-1}, Te*_{k-2}, Te*_{k-3}]
        let mut differs = false;
        for k in 0..50 {
            let theta = 0.5 * 3000.0 * (k as f64 * h).powi(2);
            let out = d.step(&sample(crate::pmsm_core::units::wrap_angle_rad(theta)), &r);
            let want = by_hand.step(
                crate::pmsm_core::units::wrap_angle_rad(theta),
                torque[2] / j,
            );
            let other = wrong.step(
                crate::pmsm_core::units::wrap_angle_rad(theta),
                torque[1] / j,
            );
            assert_eq!(out.omega_est_rad_s, want, "sample {k}");
            differs |= other != want;
            torque = [out.torque_ref_nm, torque[0], torque[1]];
        }
        assert!(differs, "the test must tell the delays apart");
    }

    #[test]
    fn two_sample_unpowered_coast_and_resync_keep_the_pipeline_aligned() {
        let cfg = DriveConfig {
            actuation_delay: ActuationDelay::TwoSample,
            ..DriveConfig::default()
        };
        let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor).unwrap();
        let mut d = DriveController::new(cfg, speed.into()).unwrap();
        spin(&mut d, 0.0, 50.0, 300);
        let [last, before, _] = d.dtc().vector_history();
        d.coast_unpowered();
        assert_eq!(
            d.dtc().vector_history(),
            [VoltageVector::V0, VoltageVector::V0, before],
            "the decision {last:?} was replaced by what the drive got: nothing, V0"
        );
        assert_eq!(d.coasted_periods(), 1);
        d.resync();
        assert_eq!(d.dtc().vector_history(), [VoltageVector::V0; 3]);
        assert_eq!(d.dtc().actuation_delay(), ActuationDelay::TwoSample);
        let out = d.step(&sample(1.0), &SpeedReference::default());
        assert!(out.torque_ref_nm.is_finite());
    }

    #[test]
    fn pi_reports_no_disturbance() {
        let cfg = DriveConfig::default();
        let pi = Pi::new(PiConfig::default(), &cfg.motor).unwrap();
        let mut d = DriveController::new(cfg, pi.into()).unwrap();
        let out = d.step(&sample(0.1), &SpeedReference::default());
        assert!(out.disturbance_est_rad_s2.is_nan());
    }
}
