//! The finite-time disturbance observer of the paper (eq. 9).
//!
//! Plant seen by the speed loop (eq. 8): `dw/dt = u + d`, `u = Te*/J`.
//!
//! ```text
//! dr1/dt = xi + u,        xi = r2 - lambda1 sqrt(l) |r1 - w|^(1/2) sign(r1 - w)
//! dr2/dt = -lambda2 l sign(r2 - xi)
//! ```
//!
//! Since `r2 - xi = lambda1 sqrt(l) |e|^(1/2) sign(e)` with `e = r1 - w`,
//! `sign(r2 - xi) = sign(e)`: this is the super-twisting observer with
//! `k1 = lambda1 sqrt(l)`, `k2 = lambda2 l`. With `sigma = r2 - d` the error
//! system is
//!
//! ```text
//! de/dt = sigma - k1 |e|^(1/2) sign(e),    dsigma/dt = -k2 sign(e) - dd/dt
//! ```
//!
//! whose origin is reached in finite time when `|dd/dt| <= L < k2`. So
//! **r2 converges to +d** (not -d as the paper's text says), and eq. 12's
//! `- J r2` is what cancels the disturbance. `lambda1`, `lambda2` are
//! dimensionless (Levant's parametrisation), `l` is in rad/s^3.
//!
//! # Settling-time bound (used by the tests)
//! Start on `e = 0` with `sigma = sigma0 > 0`. While `e > 0`, `sigma` falls
//! at least at `k2 - L`; dropping the `-k1 sqrt(e)` term, `e` is majorised by
//! `sigma0^2 / (2 (k2 - L))`, reached within `sigma0 / (k2 - L)`. Then
//! `d sqrt(e)/dt <= -k1/2`, so `e` returns to 0 within
//! `2 sqrt(e_max) / k1`, during which `sigma` moves at most `k2 + L` per
//! second. Hence one half-turn takes at most `sigma_i * c` and leaves
//! `|sigma_{i+1}| <= q |sigma_i|` with
//!
//! ```text
//! c = 1/(k2 - L) + sqrt(2) / (k1 sqrt(k2 - L)),    q = sqrt(2) (k2 + L) / (k1 sqrt(k2 - L))
//! ```
//!
//! and, if `q < 1`, the geometric series gives `T <= |sigma0| c / (1 - q)`.
//! With `L = l`: `q = sqrt(2) (lambda2 + 1) / (lambda1 sqrt(lambda2 - 1))`,
//! 0.26 for the paper's experimental (20, 10), 0.16 for its simulation
//! (60, 45).
//!
//! # Discretisation
//! Forward Euler of the `|e|^(1/2)` term overshoots once `h k1 sqrt(|e|) >
//! 2 |e|`, i.e. inside `|e| < (h k1 / 2)^2`, and `r2` then jumps by
//! `h k2` every sample: with `h = 50 us`, `l = 1.5e6`, `lambda1 = 20`,
//! `h k1 = 1.22`, a 0.37 rad/s limit cycle and 750 rad/s^2 (0.1 N m) of
//! chatter in `r2`. With small `h k1` instead it creeps and lags. We use the
//! implicit (backward-Euler) discretisation of the super-twisting algorithm
//! (Brogliato, Polyakov, Efimov, IEEE TAC 2020) with the set-valued sign,
//! solved in closed form each step:
//!
//! ```text
//! r1+ = r1 + h (r2+ - k1 |e+|^(1/2) s + u),  r2+ = r2 - h k2 s,  s in Sgn(e+),  e+ = r1+ - w+
//! z = r1 + h (r2 + u) - w+
//! |z| <= h^2 k2:  e+ = 0, s = z / (h^2 k2)             (discrete sliding)
//! else:           sqrt|e+| = positive root of x^2 + h k1 x + h^2 k2 - |z| = 0,  s = sign z
//! ```
//!
//! In discrete sliding `r1` equals the measurement and `r2` is the mean of
//! `d` over the last period, so `|r2 - d| <= L h / 2`; sliding persists while
//! `|s| <= L / k2 = 1 / lambda2 < 1`. No chattering for any `h`.

use crate::error::{positive, ConfigError};
use crate::limits::{bound, MAX_ACCEL_RAD_S2, MAX_SPEED_RAD_S};

/// Gains of the FTDO.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FtdoConfig {
    /// Dimensionless; `k1 = lambda1 sqrt(l)`.
    pub lambda1: f64,
    /// Dimensionless, > 1; `k2 = lambda2 l`.
    pub lambda2: f64,
    /// Lipschitz bound of `dd/dt`, rad/s^3.
    pub l: f64,
}

impl FtdoConfig {
    /// The paper's experimental gains with our choice of `l`: a 2 N m load
    /// step (14,800 rad/s^2 for this J) is learnt within 1.8 ms by the bound
    /// above.
    pub const PAPER_EXPERIMENT: FtdoConfig = FtdoConfig {
        lambda1: 20.0,
        lambda2: 10.0,
        l: 1.5e6,
    };
}

/// How [`Ftdo`] is discretised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FtdoDiscretisation {
    /// Implicit super-twisting, closed form (the default).
    #[default]
    Implicit,
    /// Plain forward Euler, kept to show why it is not used.
    ForwardEuler,
}

/// Finite-time disturbance observer; `r1 ~ w`, `r2 ~ +d` (rad/s^2).
#[derive(Debug, Clone, PartialEq)]
pub struct Ftdo {
    config: FtdoConfig,
    discretisation: FtdoDiscretisation,
    period_s: f64,
    k1: f64,
    k2: f64,
    /// `h k1`, `h^2 k2`, `1 / (h^2 k2)`, `h k2`: the implicit step's
    /// constants, computed once.
    hk1: f64,
    h2k2: f64,
    inv_h2k2: f64,
    hk2: f64,
    r1_rad_s: f64,
    r2_rad_s2: f64,
    initialised: bool,
}

impl Ftdo {
    /// Implicit FTDO sampled every `sample_period_s`.
    pub fn new(config: FtdoConfig, sample_period_s: f64) -> Result<Self, ConfigError> {
        Self::with_discretisation(config, sample_period_s, FtdoDiscretisation::Implicit)
    }

    /// An FTDO with a chosen discretisation.
    pub fn with_discretisation(
        config: FtdoConfig,
        sample_period_s: f64,
        discretisation: FtdoDiscretisation,
    ) -> Result<Self, ConfigError> {
        let period_s = positive("sample_period_s", sample_period_s)?;
        let lambda1 = positive("lambda1", config.lambda1)?;
        crate::error::in_range("lambda2", config.lambda2, 1.0 + 1e-9, 1e9)?;
        let l = positive("l", config.l)?;
        crate::error::in_range("l", l, 0.0, 1e12)?;
        let k1 = lambda1 * libm::sqrt(l);
        let k2 = config.lambda2 * l;
        Ok(Self {
            config,
            discretisation,
            period_s,
            k1,
            k2,
            hk1: period_s * k1,
            h2k2: period_s * period_s * k2,
            inv_h2k2: 1.0 / (period_s * period_s * k2),
            hk2: period_s * k2,
            r1_rad_s: 0.0,
            r2_rad_s2: 0.0,
            initialised: false,
        })
    }

    /// Advance to `t_k`: `omega_meas_rad_s` is `w(t_k)`, `u_rad_s2` the input
    /// `Te*/J` that acted over `[t_{k-1}, t_k]`. The first call only
    /// initialises `r1 = w`, `r2 = 0` (so `e = 0`, as the bound assumes).
    /// Non-finite inputs are ignored (no state change).
    #[inline]
    pub fn update(&mut self, omega_meas_rad_s: f64, u_rad_s2: f64) {
        if !omega_meas_rad_s.is_finite() || !u_rad_s2.is_finite() {
            return;
        }
        let w = bound(omega_meas_rad_s, MAX_SPEED_RAD_S);
        let u = bound(u_rad_s2, MAX_ACCEL_RAD_S2);
        if !self.initialised {
            self.r1_rad_s = w;
            self.r2_rad_s2 = 0.0;
            self.initialised = true;
            return;
        }
        match self.discretisation {
            FtdoDiscretisation::Implicit => self.implicit_step(w, u),
            FtdoDiscretisation::ForwardEuler => self.euler_step(w, u),
        }
        // Keep the states finite whatever the inputs did.
        self.r1_rad_s = bound(self.r1_rad_s, 2.0 * MAX_SPEED_RAD_S);
        self.r2_rad_s2 = bound(self.r2_rad_s2, MAX_ACCEL_RAD_S2);
    }

    #[inline]
    fn implicit_step(&mut self, w: f64, u: f64) {
        let h = self.period_s;
        let (hk1, h2k2) = (self.hk1, self.h2k2);
        let z = self.r1_rad_s + h * (self.r2_rad_s2 + u) - w;
        let (e, s) = if z.abs() <= h2k2 {
            (0.0, z * self.inv_h2k2)
        } else {
            // x^2 + hk1 x - c = 0, c = |z| - h^2 k2 > 0; the cancellation-free
            // form of the positive root.
            let c = z.abs() - h2k2;
            let x = 2.0 * c / (hk1 + libm::sqrt(hk1 * hk1 + 4.0 * c));
            ((x * x).copysign(z), 1.0f64.copysign(z))
        };
        self.r2_rad_s2 -= self.hk2 * s;
        self.r1_rad_s = w + e;
    }

    fn euler_step(&mut self, w: f64, u: f64) {
        let h = self.period_s;
        let e = self.r1_rad_s - w;
        let s = if e > 0.0 {
            1.0
        } else if e < 0.0 {
            -1.0
        } else {
            0.0
        };
        let xi = self.r2_rad_s2 - self.k1 * libm::sqrt(libm::fabs(e)) * s;
        self.r1_rad_s += h * (xi + u);
        self.r2_rad_s2 -= h * self.k2 * s;
    }

    /// One period without a measurement: the model `dr1/dt = r2 + u`
    /// advances, `r2` holds (no correction term without an error). Before the
    /// first update, or on a non-finite `u`, nothing changes.
    pub fn predict(&mut self, u_rad_s2: f64) {
        if !self.initialised || !u_rad_s2.is_finite() {
            return;
        }
        let u = bound(u_rad_s2, MAX_ACCEL_RAD_S2);
        self.r1_rad_s = bound(
            self.r1_rad_s + self.period_s * (self.r2_rad_s2 + u),
            2.0 * MAX_SPEED_RAD_S,
        );
    }

    /// Start from `r1 = omega_rad_s`, `r2 = disturbance_rad_s2` (a running
    /// loop handed over); returns false, changing nothing, if either is not
    /// finite.
    pub fn preset(&mut self, omega_rad_s: f64, disturbance_rad_s2: f64) -> bool {
        if !(omega_rad_s.is_finite() && disturbance_rad_s2.is_finite()) {
            return false;
        }
        self.r1_rad_s = bound(omega_rad_s, MAX_SPEED_RAD_S);
        self.r2_rad_s2 = bound(disturbance_rad_s2, MAX_ACCEL_RAD_S2);
        self.initialised = true;
        true
    }

    /// Back to zero, uninitialised (the next update starts from its speed).
    pub fn reset(&mut self) {
        self.r1_rad_s = 0.0;
        self.r2_rad_s2 = 0.0;
        self.initialised = false;
    }

    /// `r1`: the observer's speed, rad/s.
    pub fn r1_rad_s(&self) -> f64 {
        self.r1_rad_s
    }

    /// `r2`: the disturbance estimate `~ +d`, rad/s^2.
    #[inline]
    pub fn r2_rad_s2(&self) -> f64 {
        self.r2_rad_s2
    }

    /// Its configuration.
    pub fn config(&self) -> FtdoConfig {
        self.config
    }

    /// `(k1, k2)` of the super-twisting form.
    pub fn gains(&self) -> (f64, f64) {
        (self.k1, self.k2)
    }

    /// Contraction per half-turn `q` (see the module docs) when `|dd/dt| <=
    /// ddot_bound`; `None` unless `ddot_bound < k2` and `q < 1`.
    pub fn contraction_factor(&self, ddot_bound_rad_s3: f64) -> Option<f64> {
        let (k1, k2) = (self.k1, self.k2);
        let big_l = libm::fabs(ddot_bound_rad_s3);
        if big_l >= k2 {
            return None;
        }
        let q = core::f64::consts::SQRT_2 * (k2 + big_l) / (k1 * libm::sqrt(k2 - big_l));
        (q < 1.0).then_some(q)
    }

    /// Continuous-time bound on the convergence time from `e = 0`,
    /// `|r2 - d| = initial_error_rad_s2`, when `|dd/dt| <= ddot_bound`.
    pub fn settling_time_bound_s(
        &self,
        initial_error_rad_s2: f64,
        ddot_bound_rad_s3: f64,
    ) -> Option<f64> {
        let q = self.contraction_factor(ddot_bound_rad_s3)?;
        let (k1, k2) = (self.k1, self.k2);
        let big_l = libm::fabs(ddot_bound_rad_s3);
        let c = 1.0 / (k2 - big_l) + core::f64::consts::SQRT_2 / (k1 * libm::sqrt(k2 - big_l));
        Some(libm::fabs(initial_error_rad_s2) * c / (1.0 - q))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::TAU;
    use pmsm_core::SAMPLE_PERIOD_S;
    use std::vec::Vec;

    const SUBSTEPS: usize = 64;

    /// Toy plant `w_dot = u + d(t)`, integrated with `SUBSTEPS` midpoint
    /// steps per sample; `u` is held over each sample. Returns the samples
    /// of `(t_k, d(t_k), r2_k, r1_k - w_k)`.
    fn run(ftdo: &mut Ftdo, d: impl Fn(f64) -> f64, duration_s: f64) -> Vec<(f64, f64, f64, f64)> {
        let h = SAMPLE_PERIOD_S;
        let dt = h / SUBSTEPS as f64;
        let n = (duration_s / h) as usize;
        let mut w = 10.0;
        let mut out = Vec::with_capacity(n);
        let mut u_prev = 0.0;
        for k in 0..n {
            let t = k as f64 * h;
            ftdo.update(w, u_prev);
            out.push((t, d(t), ftdo.r2_rad_s2(), ftdo.r1_rad_s() - w));
            // A known, busy input: the observer must not confuse it with d.
            let u = 8000.0 * libm::sin(TAU * 37.0 * t);
            for j in 0..SUBSTEPS {
                let tm = t + (j as f64 + 0.5) * dt;
                w += dt * (u + d(tm));
            }
            u_prev = u;
        }
        out
    }

    /// Worst `|r2 - d|` and `|r1 - w|` after the derived settling time.
    fn check(ftdo_cfg: FtdoConfig, d: impl Fn(f64) -> f64, ddot_bound: f64, what: &str) {
        let h = SAMPLE_PERIOD_S;
        let mut ftdo = Ftdo::new(ftdo_cfg, h).unwrap();
        let t_settle = ftdo
            .settling_time_bound_s(d(0.0), ddot_bound)
            .expect("gains must satisfy q < 1");
        // The bound is for continuous time; allow the start sample and a few
        // samples for the discrete scheme to enter its sliding set.
        let t_check = t_settle + 5.0 * h;
        let trace = run(&mut ftdo, &d, t_check + 0.05);
        let tol_r2 = ddot_bound * h / 2.0 + 1e-9 * d(0.0).abs().max(1.0);
        let mut worst_r2: f64 = 0.0;
        let mut worst_e: f64 = 0.0;
        for (t, dk, r2, e) in &trace {
            if *t >= t_check {
                worst_r2 = worst_r2.max((r2 - dk).abs());
                worst_e = worst_e.max(e.abs());
            }
        }
        assert!(
            worst_r2 <= tol_r2,
            "{what}: |r2 - d| = {worst_r2} > {tol_r2} after {t_check} s"
        );
        assert!(worst_e <= 1e-9, "{what}: |r1 - w| = {worst_e}");
        // And it was not converged from the start: the bound is not vacuous.
        let early = trace.iter().find(|(t, ..)| *t > h).unwrap();
        assert!(
            (early.2 - early.1).abs() > 10.0 * tol_r2,
            "{what}: trivially converged"
        );
    }

    #[test]
    fn converges_in_finite_time_on_a_constant_disturbance() {
        // A 2 N m load on this J: d = -TL/J.
        let d0 = -2.0 / 1.35e-4;
        check(FtdoConfig::PAPER_EXPERIMENT, |_| d0, 0.0, "constant");
    }

    #[test]
    fn converges_in_finite_time_on_a_ramp() {
        let slope = 1.0e6; // = 0.67 l
        check(
            FtdoConfig::PAPER_EXPERIMENT,
            |t| -5000.0 + slope * t,
            slope,
            "ramp",
        );
    }

    #[test]
    fn converges_in_finite_time_on_a_sine() {
        let (amp, freq_hz) = (5000.0, 30.0);
        let ddot = amp * TAU * freq_hz; // 0.94e6 <= l
        let cfg = FtdoConfig::PAPER_EXPERIMENT;
        assert!(ddot <= cfg.l);
        check(
            cfg,
            |t| 3000.0 + amp * libm::sin(TAU * freq_hz * t + 0.4),
            ddot,
            "sine",
        );
    }

    #[test]
    fn paper_simulation_gains_also_converge() {
        let cfg = FtdoConfig {
            lambda1: 60.0,
            lambda2: 45.0,
            l: 1.5e6,
        };
        check(
            cfg,
            |t| -8000.0 + 4000.0 * libm::sin(TAU * 20.0 * t),
            4000.0 * TAU * 20.0,
            "sim gains",
        );
    }

    #[test]
    fn r2_estimates_plus_d() {
        let h = SAMPLE_PERIOD_S;
        let mut ftdo = Ftdo::new(FtdoConfig::PAPER_EXPERIMENT, h).unwrap();
        let d0 = 7000.0;
        let trace = run(&mut ftdo, |_| d0, 0.02);
        let last = trace.last().unwrap();
        assert!((last.2 - d0).abs() < 1e-6, "r2 = {} for d = {d0}", last.2);
    }

    #[test]
    fn forward_euler_chatters_where_implicit_does_not() {
        let h = SAMPLE_PERIOD_S;
        let cfg = FtdoConfig::PAPER_EXPERIMENT;
        let d0 = -14_800.0;
        let spread = |disc| {
            let mut ftdo = Ftdo::with_discretisation(cfg, h, disc).unwrap();
            let trace = run(&mut ftdo, |_| d0, 0.05);
            trace
                .iter()
                .filter(|(t, ..)| *t > 0.03)
                .map(|(_, dk, r2, _)| (r2 - dk).abs())
                .fold(0.0, f64::max)
        };
        let euler = spread(FtdoDiscretisation::ForwardEuler);
        let implicit = spread(FtdoDiscretisation::Implicit);
        let (_, k2) = Ftdo::new(cfg, h).unwrap().gains();
        // Euler's r2 keeps jumping by about h*k2 around d.
        assert!(euler > 0.5 * h * k2, "euler spread {euler}");
        assert!(implicit < 1e-6, "implicit spread {implicit}");
    }

    #[test]
    fn ignores_non_finite_and_bounds_huge_inputs() {
        let mut ftdo = Ftdo::new(FtdoConfig::PAPER_EXPERIMENT, SAMPLE_PERIOD_S).unwrap();
        ftdo.update(1.0, 0.0);
        let before = ftdo.clone();
        ftdo.update(f64::NAN, 0.0);
        ftdo.update(1.0, f64::INFINITY);
        assert_eq!(ftdo, before);
        for x in [1e300, -1e300, 1e300] {
            ftdo.update(x, -x);
            assert!(ftdo.r1_rad_s().is_finite() && ftdo.r2_rad_s2().is_finite());
        }
    }

    #[test]
    fn rejects_bad_gains() {
        let h = SAMPLE_PERIOD_S;
        let good = FtdoConfig::PAPER_EXPERIMENT;
        assert!(Ftdo::new(
            FtdoConfig {
                lambda2: 1.0,
                ..good
            },
            h
        )
        .is_err());
        assert!(Ftdo::new(
            FtdoConfig {
                lambda1: 0.0,
                ..good
            },
            h
        )
        .is_err());
        assert!(Ftdo::new(
            FtdoConfig {
                l: f64::NAN,
                ..good
            },
            h
        )
        .is_err());
        assert!(Ftdo::new(good, -1.0).is_err());
    }
}
