//! Rate- and jerk-limited speed set-point profile.
//!
//! Turns a set-point (possibly a step) into `w*` and `dw*/dt` with
//! `|dw*/dt| <= a_max` and `|d^2w*/dt^2| <= j_max`. Each sample the
//! acceleration moves at most `j_max h` towards
//! `a_des = sign(D) min(a_max, sqrt(2 0.8 j_max |D|))`, `D = target - w*`: the
//! acceleration from which braking at full jerk lands exactly on the target,
//! so the profile arrives without overshoot (0.8: a margin for the
//! one-step lag of the discrete acceleration). If a step would cross the
//! target the profile lands on it with zero acceleration (at that point the
//! acceleration is already below `1.6 j_max h`).

use crate::error::{positive, ConfigError};
use crate::limits::{bound, MAX_SPEED_RAD_S};

/// Fraction of the jerk limit the braking curve is drawn for.
const BRAKING_MARGIN: f64 = 0.8;

#[derive(Debug, Clone, Copy, PartialEq)]
/// Limits of a [`ReferenceShaper`] profile.
pub struct ReferenceShaperConfig {
    /// Acceleration limit, rad/s^2.
    pub max_accel_rad_s2: f64,
    /// Jerk limit, rad/s^3.
    pub max_jerk_rad_s3: f64,
}

impl Default for ReferenceShaperConfig {
    /// 3/4 of the 4 N m acceleration of the bare rotor (29,600 rad/s^2), so
    /// the profile leaves torque headroom; jerk so the acceleration ramps
    /// in 2 ms.
    fn default() -> Self {
        Self {
            max_accel_rad_s2: 22_000.0,
            max_jerk_rad_s3: 22_000.0 / 2e-3,
        }
    }
}

/// The set-point profile generator.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceShaper {
    config: ReferenceShaperConfig,
    period_s: f64,
    omega_rad_s: f64,
    accel_rad_s2: f64,
}

impl ReferenceShaper {
    /// A shaper at rest at 0 rad/s, stepped every `sample_period_s`.
    pub fn new(config: ReferenceShaperConfig, sample_period_s: f64) -> Result<Self, ConfigError> {
        positive("max_accel_rad_s2", config.max_accel_rad_s2)?;
        positive("max_jerk_rad_s3", config.max_jerk_rad_s3)?;
        Ok(Self {
            config,
            period_s: positive("sample_period_s", sample_period_s)?,
            omega_rad_s: 0.0,
            accel_rad_s2: 0.0,
        })
    }

    /// Advance one sample towards `target_rad_s`; returns `(w*, dw*/dt)`.
    /// A non-finite target holds the profile where it is.
    pub fn step(&mut self, target_rad_s: f64) -> (f64, f64) {
        let target = if target_rad_s.is_finite() {
            bound(target_rad_s, MAX_SPEED_RAD_S)
        } else {
            self.omega_rad_s
        };
        let ReferenceShaperConfig {
            max_accel_rad_s2: a_max,
            max_jerk_rad_s3: j_max,
        } = self.config;
        let h = self.period_s;
        let gap = target - self.omega_rad_s;
        // Braking curve drawn for BRAKING_MARGIN * j_max, so the discrete
        // acceleration (which lags a_des by up to one step) can still follow.
        let a_des = libm::copysign(
            libm::sqrt(2.0 * BRAKING_MARGIN * j_max * libm::fabs(gap)).min(a_max),
            gap,
        );
        let da = (a_des - self.accel_rad_s2).clamp(-j_max * h, j_max * h);
        let accel = self.accel_rad_s2 + da;
        let next = self.omega_rad_s + accel * h;
        if (target - next) * gap <= 0.0 {
            self.omega_rad_s = target;
            self.accel_rad_s2 = 0.0;
        } else {
            self.omega_rad_s = next;
            self.accel_rad_s2 = accel;
        }
        (self.omega_rad_s, self.accel_rad_s2)
    }

    /// Jump to a speed at rest (e.g. the measured speed when enabling).
    pub fn reset_to(&mut self, omega_rad_s: f64) {
        self.omega_rad_s = if omega_rad_s.is_finite() {
            bound(omega_rad_s, MAX_SPEED_RAD_S)
        } else {
            0.0
        };
        self.accel_rad_s2 = 0.0;
    }

    /// The shaped speed reference, rad/s.
    pub fn omega_rad_s(&self) -> f64 {
        self.omega_rad_s
    }

    /// Its acceleration, rad/s^2.
    pub fn accel_rad_s2(&self) -> f64 {
        self.accel_rad_s2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pmsm_core::SAMPLE_PERIOD_S;

    #[test]
    fn step_becomes_a_limited_profile_without_overshoot() {
        let cfg = ReferenceShaperConfig::default();
        let h = SAMPLE_PERIOD_S;
        let mut s = ReferenceShaper::new(cfg, h).unwrap();
        let target = 104.72;
        let (mut last_w, mut last_a) = (0.0, 0.0);
        let mut arrived_at = None;
        for k in 0..2000 {
            let (w, a) = s.step(target);
            assert!(a.abs() <= cfg.max_accel_rad_s2 + 1e-9);
            // Jerk limit, except the documented landing step.
            if w != target {
                assert!((a - last_a).abs() <= cfg.max_jerk_rad_s3 * h * (1.0 + 1e-9));
            } else {
                assert!(
                    last_a.abs() <= 2.0 * cfg.max_jerk_rad_s3 * h + 1e-9,
                    "{last_a}"
                );
            }
            assert!(w <= target && w >= last_w, "monotone, no overshoot");
            if w == target && arrived_at.is_none() {
                arrived_at = Some(k);
            }
            (last_w, last_a) = (w, a);
        }
        // Minimum time of a jerk-limited ramp: w / a_max + a_max / j_max.
        let t_min = target / cfg.max_accel_rad_s2 + cfg.max_accel_rad_s2 / cfg.max_jerk_rad_s3;
        let t = arrived_at.expect("arrives") as f64 * h;
        assert!(t >= 0.9 * t_min && t <= 1.2 * t_min, "{t} vs {t_min}");
    }

    #[test]
    fn non_finite_target_holds_and_reverse_works() {
        let mut s =
            ReferenceShaper::new(ReferenceShaperConfig::default(), SAMPLE_PERIOD_S).unwrap();
        for _ in 0..100 {
            s.step(50.0);
        }
        let w = s.omega_rad_s();
        let (w2, _) = s.step(f64::NAN);
        assert!(w2.is_finite() && (w2 - w).abs() < 2.0);
        for _ in 0..4000 {
            s.step(-50.0);
        }
        assert_eq!(s.omega_rad_s(), -50.0);
        assert_eq!(s.accel_rad_s2(), 0.0);
        assert!(ReferenceShaper::new(
            ReferenceShaperConfig {
                max_accel_rad_s2: 0.0,
                ..Default::default()
            },
            1e-4
        )
        .is_err());
    }
}
