//! Stator-flux observer: voltage model blended with the current model.
//!
//! Voltage model (what DTC classically integrates):
//! `dpsi/dt = u_ab - Rs i_ab`, with `u_ab` the vector that was actually on
//! the motor during the last period. A pure integrator drifts on any DC
//! error (current offset, Rs error, inverter voltage error), so it is
//! blended with the current model of a surface PMSM, which needs the
//! encoder: `psi_cm = Ls i_ab + psi_r e^{j theta_e}` (Jansen-Lorenz). The
//! closed-loop form `dpsi/dt = u - Rs i + w_c (psi_cm - psi)` is
//! `psi = s/(s+w_c) psi_vm + w_c/(s+w_c) psi_cm`: the voltage model above
//! the crossover `w_c`, the current model below it. A DC voltage error `dU`
//! then costs only `dU / w_c` of flux instead of a ramp.
//!
//! Discretisation per period h: voltage-model step with the trapezoidal mean
//! of the two current samples (the current is nearly linear over 50 us),
//! then a complementary first-order pull towards the current model with
//! weight `1 - exp(-w_c h)`.

use crate::error::{positive, ConfigError};
use pmsm_core::{AlphaBeta, MotorParams, VoltageVector};

/// The unit phasor `(cos, sin)` of the rotor's electrical angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorPhasor {
    /// cos(theta_e).
    pub cos: f64,
    /// sin(theta_e).
    pub sin: f64,
}

impl RotorPhasor {
    /// The phasor of the electrical angle `theta_e_rad`.
    #[inline]
    pub fn of(theta_e_rad: f64) -> RotorPhasor {
        let (sin, cos) = crate::trig::sincos(theta_e_rad);
        RotorPhasor { cos, sin }
    }
}

/// Default crossover: 2 pi * 10 Hz. At the 1000 rpm operating point the
/// electrical frequency is 419 rad/s, so the voltage model carries 99 % of
/// the estimate there; at standstill the current model takes over with a
/// 16 ms time constant.
pub const DEFAULT_CROSSOVER_RAD_S: f64 = 2.0 * core::f64::consts::PI * 10.0;

/// Stator-flux estimator in the stationary alpha-beta frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FluxObserver {
    rs_ohm: f64,
    ls_h: f64,
    psi_r_wb: f64,
    period_s: f64,
    crossover_rad_s: f64,
    /// Weight of the current model per period: `1 - exp(-w_c h)`.
    blend: f64,
    psi_wb: AlphaBeta,
    last_current_a: AlphaBeta,
    initialised: bool,
}

impl FluxObserver {
    /// Observer for `motor`, running every `sample_period_s`, with the
    /// voltage/current model crossover `crossover_rad_s` (> 0).
    pub fn new(
        motor: &MotorParams,
        sample_period_s: f64,
        crossover_rad_s: f64,
    ) -> Result<Self, ConfigError> {
        let period_s = positive("sample_period_s", sample_period_s)?;
        let crossover_rad_s = positive("flux_crossover_rad_s", crossover_rad_s)?;
        positive("ls_h", motor.ls_h)?;
        positive("psi_r_wb", motor.psi_r_wb)?;
        crate::error::in_range("rs_ohm", motor.rs_ohm, 0.0, 1e6)?;
        Ok(Self {
            rs_ohm: motor.rs_ohm,
            ls_h: motor.ls_h,
            psi_r_wb: motor.psi_r_wb,
            period_s,
            crossover_rad_s,
            blend: 1.0 - libm::exp(-crossover_rad_s * period_s),
            psi_wb: AlphaBeta::default(),
            last_current_a: AlphaBeta::default(),
            initialised: false,
        })
    }

    /// Forget the estimate; the next update starts from the current model.
    pub fn reset(&mut self) {
        self.initialised = false;
        self.psi_wb = AlphaBeta::default();
        self.last_current_a = AlphaBeta::default();
    }

    /// The current model `Ls i + psi_r e^{j theta_e}`.
    pub fn current_model(&self, i_ab: AlphaBeta, theta_e_rad: f64) -> AlphaBeta {
        self.current_model_at(i_ab, RotorPhasor::of(theta_e_rad))
    }

    /// [`Self::current_model`] with the rotor's `(cos, sin)` given.
    #[inline]
    pub fn current_model_at(&self, i_ab: AlphaBeta, rotor: RotorPhasor) -> AlphaBeta {
        i_ab * self.ls_h + AlphaBeta::new(self.psi_r_wb * rotor.cos, self.psi_r_wb * rotor.sin)
    }

    /// Advance to sample `t_k`. `applied` is the vector that was on the
    /// motor during `[t_{k-1}, t_k]` (the one commanded two samples ago),
    /// `dc_bus_v` the bus voltage, `i_ab` and `theta_e_rad` the sample at
    /// `t_k`. The first call after construction or reset initialises from
    /// the current model, which is exact at rest.
    pub fn update(
        &mut self,
        applied: VoltageVector,
        dc_bus_v: f64,
        i_ab: AlphaBeta,
        theta_e_rad: f64,
    ) -> AlphaBeta {
        self.update_at(applied, dc_bus_v, i_ab, RotorPhasor::of(theta_e_rad))
    }

    /// [`Self::update`] with the rotor's `(cos, sin)` at `t_k` given (the
    /// DTC computes it once for the observer and its pull-out guard).
    #[inline]
    pub fn update_at(
        &mut self,
        applied: VoltageVector,
        dc_bus_v: f64,
        i_ab: AlphaBeta,
        rotor: RotorPhasor,
    ) -> AlphaBeta {
        let psi_cm = self.current_model_at(i_ab, rotor);
        if !self.initialised {
            self.psi_wb = psi_cm;
            self.initialised = true;
        } else {
            let u = applied.alpha_beta_v(dc_bus_v);
            let i_mean = (self.last_current_a + i_ab) * 0.5;
            let psi_vm = self.psi_wb + (u - i_mean * self.rs_ohm) * self.period_s;
            self.psi_wb = psi_vm + (psi_cm - psi_vm) * self.blend;
        }
        self.last_current_a = i_ab;
        self.psi_wb
    }

    /// One period `[t_{k-1}, t_k]` without a sample: the voltage model
    /// integrates `applied` with the last measured current (the current
    /// model needs a current too, so there is no pull towards it). Before
    /// the first update nothing changes.
    pub fn coast(&mut self, applied: VoltageVector, dc_bus_v: f64) {
        if !self.initialised {
            return;
        }
        let u = applied.alpha_beta_v(dc_bus_v);
        self.psi_wb = self.psi_wb + (u - self.last_current_a * self.rs_ohm) * self.period_s;
    }

    /// Flux one period ahead, `t_{k+1}`, if `next` is on the motor during
    /// `[t_k, t_{k+1}]` and the current stays near `i_ab` (explicit step).
    pub fn predict(&self, next: VoltageVector, dc_bus_v: f64, i_ab: AlphaBeta) -> AlphaBeta {
        self.predict_from(self.psi_wb, next, dc_bus_v, i_ab)
    }

    /// The same step from a flux `psi_wb` of the caller's (a prediction
    /// already one period or more ahead).
    pub fn predict_from(
        &self,
        psi_wb: AlphaBeta,
        next: VoltageVector,
        dc_bus_v: f64,
        i_ab: AlphaBeta,
    ) -> AlphaBeta {
        psi_wb + (next.alpha_beta_v(dc_bus_v) - i_ab * self.rs_ohm) * self.period_s
    }

    /// The estimate, Wb.
    pub fn flux_wb(&self) -> AlphaBeta {
        self.psi_wb
    }

    /// `|psi_s|`, Wb.
    pub fn magnitude_wb(&self) -> f64 {
        self.psi_wb.magnitude()
    }

    /// Angle of the estimate from the alpha axis, rad in `(-pi, pi]`.
    pub fn angle_rad(&self) -> f64 {
        self.psi_wb.angle_rad()
    }

    /// Crossover of the current-model blend, rad/s.
    pub fn crossover_rad_s(&self) -> f64 {
        self.crossover_rad_s
    }

    /// Whether the observer has had its first sample.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::{Dq, SAMPLE_PERIOD_S};

    /// Exact flux of a surface PMSM for given dq current at angle theta_e.
    fn true_flux(m: &MotorParams, i_dq: Dq, theta_e: f64) -> AlphaBeta {
        Dq::new(m.psi_r_wb + m.ls_h * i_dq.d, m.ls_h * i_dq.q).to_alpha_beta(theta_e)
    }

    #[test]
    fn starts_from_the_current_model() {
        let m = MotorParams::PAPER_TABLE1;
        let mut obs = FluxObserver::new(&m, SAMPLE_PERIOD_S, DEFAULT_CROSSOVER_RAD_S).unwrap();
        let i = Dq::new(0.0, 2.0).to_alpha_beta(1.0);
        let psi = obs.update(VoltageVector::V3, 311.0, i, 1.0);
        let want = true_flux(&m, Dq::new(0.0, 2.0), 1.0);
        assert!((psi - want).magnitude() < 1e-12);
    }

    #[test]
    fn voltage_model_integrates_the_applied_vector() {
        // Locked rotor, no current: the flux moves by V*h along the vector.
        let m = MotorParams::PAPER_TABLE1;
        let mut obs = FluxObserver::new(&m, SAMPLE_PERIOD_S, 1e-9).unwrap();
        obs.update(VoltageVector::V0, 311.0, AlphaBeta::default(), 0.0);
        let before = obs.flux_wb();
        obs.update(VoltageVector::V3, 300.0, AlphaBeta::default(), 0.0);
        let step = obs.flux_wb() - before;
        let want = VoltageVector::V3.alpha_beta_v(300.0) * SAMPLE_PERIOD_S;
        assert!((step - want).magnitude() < 1e-9, "{step:?} vs {want:?}");
    }

    #[test]
    fn dc_voltage_error_is_bounded_by_the_crossover() {
        // Rotor at rest, flux exactly psi_r; the "voltage" seen contains a
        // constant error equivalent to a current offset through Rs. A pure
        // integrator would drift without bound; the blend settles at
        // dU / w_c.
        let m = MotorParams::PAPER_TABLE1;
        let wc = DEFAULT_CROSSOVER_RAD_S;
        let mut obs = FluxObserver::new(&m, SAMPLE_PERIOD_S, wc).unwrap();
        let offset = AlphaBeta::new(0.05, 0.0); // 50 mA measured, none real
        obs.update(VoltageVector::V0, 311.0, AlphaBeta::default(), 0.0);
        for _ in 0..40_000 {
            obs.update(VoltageVector::V0, 311.0, offset, 0.0);
        }
        let err = obs.flux_wb() - true_flux(&m, Dq::default(), 0.0);
        // Current-model error Ls*offset plus voltage-model error Rs*offset/w_c.
        let bound = m.ls_h * 0.05 + m.rs_ohm * 0.05 / wc;
        assert!(
            err.magnitude() <= bound * 1.01,
            "{} > {}",
            err.magnitude(),
            bound
        );
        assert!(err.magnitude() > 0.5 * m.rs_ohm * 0.05 / wc);
    }

    #[test]
    fn prediction_adds_one_period_of_voltage() {
        let m = MotorParams::PAPER_TABLE1;
        let mut obs = FluxObserver::new(&m, SAMPLE_PERIOD_S, DEFAULT_CROSSOVER_RAD_S).unwrap();
        obs.update(VoltageVector::V0, 311.0, AlphaBeta::default(), 0.0);
        let p = obs.predict(VoltageVector::V1, 311.0, AlphaBeta::default());
        let dpsi = p - obs.flux_wb();
        assert!((dpsi.alpha - 311.0 * 2.0 / 3.0 * SAMPLE_PERIOD_S).abs() < 1e-12);
        assert!(dpsi.beta.abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_config() {
        let m = MotorParams::PAPER_TABLE1;
        assert!(FluxObserver::new(&m, 0.0, 10.0).is_err());
        assert!(FluxObserver::new(&m, SAMPLE_PERIOD_S, f64::NAN).is_err());
        let bad = MotorParams { ls_h: -1.0, ..m };
        assert!(FluxObserver::new(&bad, SAMPLE_PERIOD_S, 10.0).is_err());
    }
}
