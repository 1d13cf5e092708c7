//! PI speed controller with clamping anti-windup.

use super::{Handover, SpeedController, SpeedLoopInput, TorqueLimit};
use crate::error::{positive, ConfigError};
use pmsm_core::{MotorParams, SAMPLE_PERIOD_S};

/// How fast a preset's transfer term fades, as a multiple of `kp`: as fast
/// as the disturbance observers of the tuned design
/// ([`super::design::LoopDesign::TUNED`]'s `observer_multiple`), so the
/// handed-over torque gives way to the PI's own in a few samples.
pub const TRANSFER_RATE_PER_KP: f64 = 8.0;

/// `Te* = J (kp e + ki integral(e))`, `e = w* - w` in rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiConfig {
    /// 1/s.
    pub kp: f64,
    /// 1/s^2.
    pub ki: f64,
    /// Torque-reference limit.
    pub limit: TorqueLimit,
}

impl PiConfig {
    /// Closed loop `s^2 + kp s + ki` with a double pole at `-omega_n`:
    /// `kp = 2 omega_n`, `ki = omega_n^2`.
    pub fn critically_damped(omega_n_rad_s: f64, limit: TorqueLimit) -> Self {
        Self {
            kp: 2.0 * omega_n_rad_s,
            ki: omega_n_rad_s * omega_n_rad_s,
            limit,
        }
    }
}

impl Default for PiConfig {
    /// The tuned gains: [`super::design::LoopDesign::TUNED`].
    fn default() -> Self {
        super::design::pi(&super::design::LoopDesign::TUNED)
    }
}

/// PI controller. Anti-windup by clamping (conditional integration): the
/// integrator stops while the output is saturated and the error pushes it
/// further into saturation, and the integral term alone never exceeds the
/// limit. So after the torque-limited start the integrator holds only what
/// the unsaturated loop needs and the overshoot stays that of the linear
/// loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Pi {
    config: PiConfig,
    j_kg_m2: f64,
    period_s: f64,
    integral_rad: f64,
    /// What a preset handed over beyond `J (kp e + ki integral)`, N m:
    /// added to the output, decaying by `transfer_decay` a step.
    transfer_nm: f64,
    transfer_decay: f64,
    last_torque_nm: f64,
}

impl Pi {
    /// At the project's sample period.
    pub fn new(config: PiConfig, motor: &MotorParams) -> Result<Self, ConfigError> {
        Self::with_sample_period(config, motor, SAMPLE_PERIOD_S)
    }

    /// At another sample period, s.
    pub fn with_sample_period(
        config: PiConfig,
        motor: &MotorParams,
        sample_period_s: f64,
    ) -> Result<Self, ConfigError> {
        positive("kp", config.kp)?;
        positive("ki", config.ki)?;
        config.limit.validated()?;
        Ok(Self {
            config,
            j_kg_m2: positive("j_kg_m2", motor.j_kg_m2)?,
            period_s: positive("sample_period_s", sample_period_s)?,
            integral_rad: 0.0,
            transfer_nm: 0.0,
            // The linear loop's own rate, `de/dt = -kp e`.
            transfer_decay: libm::exp(-TRANSFER_RATE_PER_KP * config.kp * sample_period_s),
            last_torque_nm: 0.0,
        })
    }

    /// Its configuration.
    pub fn config(&self) -> PiConfig {
        self.config
    }
}

impl SpeedController for Pi {
    fn step(&mut self, input: &SpeedLoopInput) -> f64 {
        let Some(input) = input.bounded() else {
            return self.last_torque_nm;
        };
        let PiConfig { kp, ki, limit } = self.config;
        let j = self.j_kg_m2;
        let e = input.omega_ref_rad_s - input.omega_meas_rad_s;
        let transfer = self.transfer_nm;
        let candidate = self.integral_rad + self.period_s * e;
        let unsaturated = j * (kp * e + ki * candidate) + transfer;
        let winding_up = unsaturated.abs() > limit.max_nm && unsaturated * e > 0.0;
        if !winding_up {
            self.integral_rad = candidate;
        }
        let integral_max = limit.max_nm / (j * ki);
        self.integral_rad = self.integral_rad.clamp(-integral_max, integral_max);
        self.last_torque_nm = limit.clamp(j * (kp * e + ki * self.integral_rad) + transfer);
        self.transfer_nm = transfer * self.transfer_decay;
        self.last_torque_nm
    }

    /// Holds: integrating an unmeasured error would be a guess.
    fn coast_unpowered(&mut self) -> f64 {
        self.last_torque_nm
    }

    /// Bumpless on both counts. The integrator takes over the steady
    /// torque ([`Handover::steady_torque_ref_nm`]): it is the PI's only
    /// load estimate and recovers at its zero (`ki / kp`, slow), so a
    /// sample of the outgoing law's ripple in it would move the speed by
    /// 10-20 rpm. The rest of the handed-over torque reference is the
    /// transfer term, so the first step on the handover's speeds gives
    /// exactly that torque; the term then fades at [`TRANSFER_RATE_PER_KP`]
    /// times the loop bandwidth, a few samples. Both within the anti-windup
    /// bound of [`Self::step`]; a torque beyond the limit is taken as the
    /// limit.
    fn preset(&mut self, h: &Handover) {
        self.reset();
        let e = h.omega_ref_rad_s - h.omega_meas_rad_s;
        let (te, steady) = (h.torque_ref_nm, h.steady_torque_ref_nm);
        if !(e.is_finite() && te.is_finite() && steady.is_finite()) {
            return;
        }
        let PiConfig { kp, ki, limit } = self.config;
        let (j, ts) = (self.j_kg_m2, self.period_s);
        let te = limit.clamp(te);
        let integral_max = limit.max_nm / (j * ki);
        // `J ki integral = steady` after the first step, which integrates
        // its error once more.
        let integral = (limit.clamp(steady) / (j * ki) - ts * e).clamp(-integral_max, integral_max);
        self.integral_rad = integral;
        // te = J (kp e + ki (integral + Ts e)) + transfer on the first step.
        self.transfer_nm = te - j * (kp * e + ki * (integral + ts * e));
        self.last_torque_nm = te;
    }

    fn reset(&mut self) {
        self.integral_rad = 0.0;
        self.transfer_nm = 0.0;
        self.last_torque_nm = 0.0;
    }

    fn name(&self) -> &'static str {
        "PI"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrator_does_not_wind_up_in_saturation() {
        let m = MotorParams::PAPER_TABLE1;
        let mut pi = Pi::new(PiConfig::default(), &m).unwrap();
        let input = SpeedLoopInput {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: 0.0,
        };
        for _ in 0..10_000 {
            assert_eq!(pi.step(&input), 4.0);
        }
        // Held at the value reached when saturation began, far below the
        // 0.5 s * 100 rad/s = 50 rad a free integrator would hold.
        assert!(pi.integral_rad < 0.01, "{}", pi.integral_rad);
    }

    fn handover(e_rad_s: f64, te_nm: f64, steady_nm: f64) -> Handover {
        Handover {
            omega_meas_rad_s: 100.0 - e_rad_s,
            omega_ref_rad_s: 100.0,
            torque_ref_nm: te_nm,
            steady_torque_ref_nm: steady_nm,
            disturbance_rad_s2: -steady_nm / MotorParams::PAPER_TABLE1.j_kg_m2,
        }
    }

    fn input_of(h: &Handover) -> SpeedLoopInput {
        SpeedLoopInput {
            omega_ref_rad_s: h.omega_ref_rad_s,
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: h.omega_meas_rad_s,
        }
    }

    #[test]
    fn preset_gives_the_handed_over_torque_first_then_holds_the_steady_one() {
        // A switch on a ripple peak: Te* 2.45 N m where 2.1 holds the load.
        let m = MotorParams::PAPER_TABLE1;
        let mut pi = Pi::new(PiConfig::default(), &m).unwrap();
        let h = handover(0.05, 2.45, 2.1);
        pi.preset(&h);
        let first = pi.step(&input_of(&h));
        assert!((first - 2.45).abs() < 1e-12, "first step {first}");
        // The integrator holds the steady torque, not the peak.
        let j_ki = m.j_kg_m2 * pi.config.ki;
        assert!((j_ki * pi.integral_rad - 2.1).abs() < 1e-12);
        // The transfer fades within 20 samples: then only the PI's own
        // proportional share of the 0.05 rad/s error stays on top.
        let own = m.j_kg_m2 * pi.config.kp * 0.05;
        let mut last = first;
        for _ in 0..20 {
            last = pi.step(&input_of(&h));
        }
        assert!((last - 2.1 - own).abs() < 0.01, "after 20 samples {last}");
    }

    #[test]
    fn preset_respects_the_limit_and_the_anti_windup_bound() {
        let m = MotorParams::PAPER_TABLE1;
        let mut pi = Pi::new(PiConfig::default(), &m).unwrap();
        // Beyond the limit: taken as the limit, the integral within its
        // bound, the output never past the limit.
        let h = handover(0.0, 9.0, 9.0);
        pi.preset(&h);
        let integral_max = 4.0 / (m.j_kg_m2 * pi.config.ki);
        assert!(pi.integral_rad.abs() <= integral_max);
        for _ in 0..100 {
            let out = pi.step(&input_of(&h));
            assert!(out <= 4.0 && (out - 4.0).abs() < 1e-9, "{out}");
        }
        // A non-finite steady torque leaves it reset.
        pi.preset(&handover(0.0, 1.0, f64::NAN));
        assert_eq!(pi.integral_rad, 0.0);
        assert_eq!(pi.transfer_nm, 0.0);
    }

    #[test]
    fn rejects_bad_gains() {
        let m = MotorParams::PAPER_TABLE1;
        let good = PiConfig::default();
        assert!(Pi::new(PiConfig { kp: -1.0, ..good }, &m).is_err());
        assert!(Pi::new(
            PiConfig {
                ki: f64::NAN,
                ..good
            },
            &m
        )
        .is_err());
        let no_limit = PiConfig {
            limit: TorqueLimit { max_nm: 0.0 },
            ..good
        };
        assert!(Pi::new(no_limit, &m).is_err());
    }
}
