//! Speed from the encoder angle: a third-order angle-tracking observer.
//!
//! A 17-bit encoder sampled every 50 us resolves 2 pi / 2^17 rad per count,
//! i.e. 9.2 rpm per count per sample: differencing is useless. The observer
//! tracks angle, speed and acceleration `[theta, w, a]` with the
//! constant-acceleration model, as a predictor-corrector (alpha-beta-gamma)
//! filter:
//!
//! ```text
//! predict:  theta- = theta + h w + h^2/2 (a + u),  w- = w + h (a + u),  a- = a
//! correct:  e = wrap(theta_meas - theta-)
//!           theta = theta- + g1 e,  w = w- + g2 e,  a = a- + g3 e
//! ```
//!
//! `u` is an optional acceleration feed-forward (the torque reference over
//! J); then `a` only has to learn the unknown part (load, friction). The
//! gains put all three poles of the error dynamics at `z = exp(-w_b h)`,
//! the discrete image of a triple pole at `-w_b` (`w_b` = bandwidth):
//! `g1 = 1 - r^3`, `g2 = 3 (1-r)^2 (1+r) / (2h)`, `g3 = (1-r)^3 / h^2`.
//! Being type-3, it follows a constant acceleration with no steady speed
//! error, with or without feed-forward.

use crate::error::{positive, ConfigError};
use crate::limits::{bound, wrap_angle_exact, wrap_delta_exact, MAX_ACCEL_RAD_S2, MAX_SPEED_RAD_S};

/// Default bandwidth, rad/s: fast enough that the speed loops (a few
/// hundred rad/s) see little lag, slow enough that one encoder count of
/// quantisation moves the estimate by well under 1 rpm.
pub const DEFAULT_BANDWIDTH_RAD_S: f64 = 2000.0;

/// Largest angle innovation corrected, rad: 0.5 rad is a hundred periods
/// at 1000 rpm. A larger one means the prediction lost the angle.
pub const INNOVATION_GATE_RAD: f64 = 0.5;

/// Angle-tracking observer of mechanical speed.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedEstimator {
    period_s: f64,
    /// `h^2 / 2`, s^2, as `0.5 * h * h` rounds it.
    half_period_sq_s2: f64,
    bandwidth_rad_s: f64,
    torque_feedforward: bool,
    g1: f64,
    g2: f64,
    g3: f64,
    theta_rad: f64,
    omega_rad_s: f64,
    accel_rad_s2: f64,
    initialised: bool,
    /// The speed after the last correction by a measured angle: what a
    /// re-anchor restarts from (predictions across a gap are guesses).
    measured_omega_rad_s: f64,
}

impl SpeedEstimator {
    /// Observer with all poles at `-bandwidth_rad_s`, sampled every
    /// `sample_period_s`. `torque_feedforward` says whether the caller's
    /// acceleration feed-forward is used (else it is ignored). Requires
    /// `bandwidth * period < 1` (well inside the discrete stability limit).
    pub fn new(
        bandwidth_rad_s: f64,
        sample_period_s: f64,
        torque_feedforward: bool,
    ) -> Result<Self, ConfigError> {
        let h = positive("sample_period_s", sample_period_s)?;
        let wb = positive("speed_estimator_bandwidth_rad_s", bandwidth_rad_s)?;
        crate::error::in_range("speed_estimator_bandwidth_rad_s * period", wb * h, 0.0, 1.0)?;
        let r = libm::exp(-wb * h);
        let one_minus = 1.0 - r;
        Ok(Self {
            period_s: h,
            half_period_sq_s2: 0.5 * h * h,
            bandwidth_rad_s: wb,
            torque_feedforward,
            g1: 1.0 - r * r * r,
            g2: 3.0 * one_minus * one_minus * (1.0 + r) / (2.0 * h),
            g3: one_minus * one_minus * one_minus / (h * h),
            theta_rad: 0.0,
            omega_rad_s: 0.0,
            accel_rad_s2: 0.0,
            initialised: false,
            measured_omega_rad_s: 0.0,
        })
    }

    /// Feed the encoder angle at `t_k` (rad, any finite value; wrapped) and
    /// the known acceleration over `[t_{k-1}, t_k]` (rad/s^2, used only with
    /// feed-forward on). Returns the speed estimate at `t_k`, rad/s. A
    /// non-finite angle is ignored (the estimate coasts one period).
    #[inline]
    pub fn step(&mut self, theta_m_rad: f64, accel_feedforward_rad_s2: f64) -> f64 {
        let omega = self.step_on(theta_m_rad, accel_feedforward_rad_s2);
        if theta_m_rad.is_finite() {
            self.measured_omega_rad_s = omega;
        }
        omega
    }

    /// [`Self::step`] on an angle that was predicted, not measured (a lost
    /// sample bridged on the model): the same arithmetic, but a later
    /// [`Self::reanchor`] does not start from it.
    pub fn step_predicted(&mut self, theta_m_rad: f64, accel_feedforward_rad_s2: f64) -> f64 {
        self.step_on(theta_m_rad, accel_feedforward_rad_s2)
    }

    #[inline]
    fn step_on(&mut self, theta_m_rad: f64, accel_feedforward_rad_s2: f64) -> f64 {
        if !self.initialised {
            if theta_m_rad.is_finite() {
                self.theta_rad = wrap_angle_exact(theta_m_rad);
                self.initialised = true;
            }
            return self.omega_rad_s;
        }
        let h = self.period_s;
        let u = if self.torque_feedforward {
            bound(accel_feedforward_rad_s2, MAX_ACCEL_RAD_S2)
        } else {
            0.0
        };
        let a = self.accel_rad_s2 + u;
        let theta_pred = self.theta_rad + h * self.omega_rad_s + self.half_period_sq_s2 * a;
        let omega_pred = self.omega_rad_s + h * a;
        let innovation = if theta_m_rad.is_finite() {
            wrap_delta_exact(theta_m_rad - theta_pred)
        } else {
            0.0
        };
        if innovation.abs() > INNOVATION_GATE_RAD {
            // The prediction has lost the angle (a gap longer than the
            // estimate could bridge): a correction this large would wrap
            // and push the wrong way. Re-anchor on the angle, from the last
            // measured speed.
            self.theta_rad = wrap_angle_exact(theta_m_rad);
            self.omega_rad_s = self.measured_omega_rad_s;
            self.accel_rad_s2 = 0.0;
            return self.omega_rad_s;
        }
        self.theta_rad = wrap_angle_exact(theta_pred + self.g1 * innovation);
        self.omega_rad_s = bound(omega_pred + self.g2 * innovation, MAX_SPEED_RAD_S);
        self.accel_rad_s2 = bound(self.accel_rad_s2 + self.g3 * innovation, MAX_ACCEL_RAD_S2);
        self.omega_rad_s
    }

    /// One period without an angle: the constant-acceleration model
    /// predicts (with the feed-forward), nothing is corrected. Returns the
    /// predicted speed, rad/s.
    pub fn predict(&mut self, accel_feedforward_rad_s2: f64) -> f64 {
        self.step(f64::NAN, accel_feedforward_rad_s2)
    }

    /// Start again from the next angle, keeping the speed: after a gap in
    /// the samples the rotor has gone on turning, so the next angle anchors
    /// the estimate and the speed of the last measured sample is its best
    /// start (a restart at rest would see the whole speed as an error). The
    /// speed predicted across the gap is dropped: it integrated a torque
    /// the drive may not have produced (V0 after a loss, gates off), and a
    /// long prediction can be wrong by more than the angle can correct
    /// (the innovation wraps at half a turn). The acceleration state is
    /// dropped too.
    pub fn reanchor(&mut self) {
        self.omega_rad_s = self.measured_omega_rad_s;
        self.accel_rad_s2 = 0.0;
        self.initialised = false;
    }

    /// Start again from the next angle, at rest.
    pub fn reset(&mut self) {
        self.theta_rad = 0.0;
        self.omega_rad_s = 0.0;
        self.measured_omega_rad_s = 0.0;
        self.accel_rad_s2 = 0.0;
        self.initialised = false;
    }

    /// The speed estimate, rad/s (mechanical).
    pub fn omega_rad_s(&self) -> f64 {
        self.omega_rad_s
    }

    /// Filtered angle, rad in `[0, 2 pi)`.
    pub fn angle_rad(&self) -> f64 {
        self.theta_rad
    }

    /// Estimated acceleration not covered by the feed-forward, rad/s^2.
    pub fn unknown_acceleration_rad_s2(&self) -> f64 {
        self.accel_rad_s2
    }

    /// The observer's bandwidth, rad/s.
    pub fn bandwidth_rad_s(&self) -> f64 {
        self.bandwidth_rad_s
    }

    /// Correction gains `[g1, g2, g3]` (for analysis and tests).
    pub fn gains(&self) -> [f64; 3] {
        [self.g1, self.g2, self.g3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::TAU;
    use pmsm_core::scaling::{angle_to_counts, counts_to_angle_rad};
    use pmsm_core::units::rpm_to_rad_s;
    use pmsm_core::SAMPLE_PERIOD_S;

    /// l1 norm of the response of the speed estimate to a unit impulse in
    /// the measured angle: the worst-case gain from angle error (rad) to
    /// speed error (rad/s). Computed from the error dynamics
    /// `x_k = (I - K H) F x_{k-1}` started at `x = K`.
    fn speed_gain_l1(est: &SpeedEstimator) -> f64 {
        let h = SAMPLE_PERIOD_S;
        let [g1, g2, g3] = est.gains();
        let mut x = [g1, g2, g3];
        let mut sum = 0.0;
        for _ in 0..200_000 {
            sum += x[1].abs();
            let p = [x[0] + h * x[1] + 0.5 * h * h * x[2], x[1] + h * x[2], x[2]];
            x = [p[0] - g1 * p[0], p[1] - g2 * p[0], p[2] - g3 * p[0]];
        }
        sum
    }

    fn quantised(theta: f64) -> f64 {
        counts_to_angle_rad(angle_to_counts(theta))
    }

    /// An estimator that has tracked a constant `w_rad_s` for 0.2 s (4 000
    /// exact angles, no feed-forward), and the angle it will see next.
    fn settled_at(w_rad_s: f64, feedforward: bool) -> (SpeedEstimator, f64) {
        let h = SAMPLE_PERIOD_S;
        let mut est = SpeedEstimator::new(DEFAULT_BANDWIDTH_RAD_S, h, feedforward).unwrap();
        let mut theta = 0.0;
        for _ in 0..4000 {
            est.step(wrap_angle_exact(theta), 0.0);
            theta += w_rad_s * h;
        }
        (est, theta)
    }

    #[test]
    fn tracks_a_quantised_ramp_within_the_derived_bound() {
        // 1000 rpm, angle through a 17-bit floor quantiser. The quantisation
        // error lies in [0, q): its constant half only shifts the angle, the
        // varying part (|.| <= q/2) moves the speed by at most l1 * q/2.
        let h = SAMPLE_PERIOD_S;
        let mut est = SpeedEstimator::new(DEFAULT_BANDWIDTH_RAD_S, h, false).unwrap();
        let w = rpm_to_rad_s(1000.0);
        let q = TAU / (1u32 << 17) as f64;
        let bound = speed_gain_l1(&est) * q / 2.0;
        assert!(
            bound < rpm_to_rad_s(1.0),
            "design promise: < 1 rpm, got {bound}"
        );
        // Start-up transient from rest: t^2 exp(-w_b t) is < 1e-6 by 20 / w_b.
        let settle = 20.0 / DEFAULT_BANDWIDTH_RAD_S;
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            let t = k as f64 * h;
            let omega = est.step(quantised(0.3 + w * t), 0.0);
            if t > settle {
                worst = worst.max((omega - w).abs());
            }
        }
        assert!(worst <= bound, "worst {worst} > bound {bound}");
    }

    #[test]
    fn constant_acceleration_gives_no_steady_error() {
        // 0 -> 1000 rpm in 3.5 ms is the torque-limited start; here a
        // constant 20,000 rad/s^2 over 10 ms = 20 / w_b (no quantisation, no feed-forward).
        let h = SAMPLE_PERIOD_S;
        for ff in [false, true] {
            let mut est = SpeedEstimator::new(DEFAULT_BANDWIDTH_RAD_S, h, ff).unwrap();
            let acc = 20_000.0;
            let mut last_err = f64::NAN;
            for k in 0..200 {
                let t = k as f64 * h;
                let ff_acc = if ff { acc } else { 0.0 };
                let omega = est.step(0.5 * acc * t * t, ff_acc);
                last_err = omega - acc * t;
            }
            assert!(
                last_err.abs() < 1e-6 * acc * 200.0 * h,
                "ff {ff}: {last_err}"
            );
        }
    }

    #[test]
    fn feedforward_cuts_the_lag_of_a_torque_step() {
        // A known acceleration step: with feed-forward the estimate follows
        // it at once; without, it lags by the observer's dynamics.
        let h = SAMPLE_PERIOD_S;
        let acc = 29_000.0;
        let run = |ff: bool| {
            let mut est = SpeedEstimator::new(DEFAULT_BANDWIDTH_RAD_S, h, ff).unwrap();
            let mut worst: f64 = 0.0;
            for k in 0..40 {
                let t = k as f64 * h;
                let omega = est.step(0.5 * acc * t * t, acc);
                worst = worst.max((omega - acc * t).abs());
            }
            worst
        };
        let (with, without) = (run(true), run(false));
        assert!(with < 0.01 * without, "with {with}, without {without}");
    }

    #[test]
    fn wraps_through_zero_and_survives_garbage() {
        let h = SAMPLE_PERIOD_S;
        let mut est = SpeedEstimator::new(DEFAULT_BANDWIDTH_RAD_S, h, false).unwrap();
        let w = -300.0; // backwards through the 0/2pi seam many times
        for k in 0..4000 {
            est.step(wrap_angle_exact(w * k as f64 * h), 0.0);
        }
        assert!((est.omega_rad_s() - w).abs() < 1e-6);
        for x in [f64::NAN, 1e300, -1e300, f64::INFINITY] {
            let o = est.step(x, 1e300);
            assert!(o.is_finite() && o.abs() <= MAX_SPEED_RAD_S);
        }
        assert!(SpeedEstimator::new(0.0, h, false).is_err());
        assert!(SpeedEstimator::new(1e6, h, false).is_err());
    }

    #[test]
    fn reanchor_restarts_from_the_last_measured_speed_not_the_prediction() {
        // 100 rad/s measured, then 200 periods predicted with a full-torque
        // feed-forward the drive never produced (V0 after losses): the
        // prediction runs away; a re-anchor goes back to the measured speed
        // and the next angle anchors it.
        let h = SAMPLE_PERIOD_S;
        let w = 100.0;
        let (mut est, mut theta) = settled_at(w, true);
        let measured = est.omega_rad_s();
        assert!((measured - w).abs() < 1e-6);
        let accel = 4.0 / 1.35e-4; // 4 N m over the paper's inertia
        for _ in 0..200 {
            est.predict(accel);
            theta += w * h;
        }
        // Steps on predicted angles (a lost sample bridged on the model)
        // do not count as measured either.
        for _ in 0..5 {
            let predicted = est.angle_rad() + est.omega_rad_s() * h;
            est.step_predicted(wrap_angle_exact(predicted), accel);
            theta += w * h;
        }
        assert!(est.omega_rad_s() - w > 250.0, "the prediction ran away");
        est.reanchor();
        assert_eq!(est.omega_rad_s(), measured);
        let first = est.step(wrap_angle_exact(theta), 0.0);
        assert_eq!(
            first, measured,
            "the first angle after a re-anchor anchors only"
        );
        theta += w * h;
        let next = est.step(wrap_angle_exact(theta), 0.0);
        assert!((next - w).abs() < 1e-3, "bumpless: {next}");
    }

    #[test]
    fn an_angle_the_prediction_lost_re_anchors_instead_of_wrapping() {
        let h = SAMPLE_PERIOD_S;
        let w = 100.0;
        let (mut est, mut theta) = settled_at(w, false);
        // 2 rad away from where the estimate expects it (a long gap): a
        // correction would wrap; the estimator re-anchors at the measured
        // speed and tracks on.
        theta += 2.0;
        let after = est.step(wrap_angle_exact(theta), 0.0);
        assert!((after - w).abs() < 1e-6, "{after}");
        assert!((est.angle_rad() - wrap_angle_exact(theta)).abs() < 1e-12);
        theta += w * h;
        let next = est.step(wrap_angle_exact(theta), 0.0);
        assert!((next - w).abs() < 0.1, "{next}");
    }
}
