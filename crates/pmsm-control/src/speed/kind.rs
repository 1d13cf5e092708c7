//! Controller selection: every speed controller by name, and the gains to
//! build any of them. A daemon builds its controller here, so that running
//! the loop needs neither the experiment nor its plots.

use core::fmt;
use core::str::FromStr;

use super::{
    AnySpeedController, FtcFtdo, FtcFtdoConfig, FtcFtdoPlus, FtcFtdoPlusConfig, PEso, PEsoConfig,
    Pi, PiConfig, TorqueLimit,
};
use crate::error::ConfigError;
use pmsm_core::MotorParams;

/// The speed controllers, by name.
///
/// Their names (`Display`, `FromStr`, serde) are `pi`, `p-eso`, `ftc-ftdo`
/// and `ftc-ftdo-plus`.
///
/// ```
/// use pmsm_control::ControllerKind;
/// let kind: ControllerKind = "ftc-ftdo".parse().unwrap();
/// assert_eq!(kind, ControllerKind::FtcFtdo);
/// assert_eq!(kind.to_string(), "ftc-ftdo");
/// assert!("pid".parse::<ControllerKind>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "kebab-case")
)]
pub enum ControllerKind {
    /// PI speed controller.
    Pi,
    /// Proportional controller with an extended state observer.
    PEso,
    /// The paper's finite-time controller with finite-time disturbance
    /// observer.
    FtcFtdo,
    /// Our improved composite law (not in the paper): FTC+FTDO with a
    /// shaped set-point and feed-forward lead, linear plus fractional
    /// feedback.
    FtcFtdoPlus,
}

impl ControllerKind {
    /// All of them: the paper's three in its order, then ours.
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Pi,
        ControllerKind::PEso,
        ControllerKind::FtcFtdo,
        ControllerKind::FtcFtdoPlus,
    ];

    /// A tour of run-time switches that, from FTC+FTDO (the default),
    /// makes every ordered pair of the four controllers exactly once and
    /// ends where it began: what a test of the bumpless switch walks.
    pub const SWITCH_TOUR: [ControllerKind; 12] = {
        use ControllerKind::*;
        [
            Pi,
            PEso,
            FtcFtdo,
            FtcFtdoPlus,
            Pi,
            FtcFtdo,
            PEso,
            FtcFtdoPlus,
            PEso,
            Pi,
            FtcFtdoPlus,
            FtcFtdo,
        ]
    };

    /// Name in JSON, TOML and on the command line.
    pub fn key(self) -> &'static str {
        match self {
            ControllerKind::Pi => "pi",
            ControllerKind::PEso => "p-eso",
            ControllerKind::FtcFtdo => "ftc-ftdo",
            ControllerKind::FtcFtdoPlus => "ftc-ftdo-plus",
        }
    }

    /// Name as the paper prints it.
    pub fn label(self) -> &'static str {
        match self {
            ControllerKind::Pi => "PI",
            ControllerKind::PEso => "P+ESO",
            ControllerKind::FtcFtdo => "FTC+FTDO",
            ControllerKind::FtcFtdoPlus => "FTC+FTDO+",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.key())
    }
}

/// A name that is not one of [`ControllerKind`]'s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownController;

impl fmt::Display for UnknownController {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("unknown controller (expected pi, p-eso, ftc-ftdo or ftc-ftdo-plus)")
    }
}

impl core::error::Error for UnknownController {}

impl FromStr for ControllerKind {
    type Err = UnknownController;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|k| k.key() == s)
            .ok_or(UnknownController)
    }
}

/// The gains of every speed controller; [`SpeedGains::build`] makes any of
/// them. The defaults are the tuned gains of `docs/control.md`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedGains {
    /// PI gains.
    pub pi: PiConfig,
    /// P+ESO gains.
    pub p_eso: PEsoConfig,
    /// FTC+FTDO gains.
    pub ftc_ftdo: FtcFtdoConfig,
    /// FTC+FTDO+ (ours) gains.
    pub ftc_ftdo_plus: FtcFtdoPlusConfig,
}

impl SpeedGains {
    /// The `kind` controller for `motor` at `sample_period_s`, its torque
    /// limit replaced by `limit` (so that every controller of a comparison
    /// shares one limit).
    ///
    /// ```
    /// use pmsm_control::{ControllerKind, SpeedController, SpeedGains, TorqueLimit};
    /// use pmsm_control::pmsm_core::{MotorParams, SAMPLE_PERIOD_S};
    /// let c = SpeedGains::default()
    ///     .build(ControllerKind::FtcFtdo, &MotorParams::PAPER_TABLE1, SAMPLE_PERIOD_S, TorqueLimit::PROJECT)
    ///     .unwrap();
    /// assert_eq!(c.limit(), TorqueLimit::PROJECT);
    /// ```
    pub fn build(
        &self,
        kind: ControllerKind,
        motor: &MotorParams,
        sample_period_s: f64,
        limit: TorqueLimit,
    ) -> Result<AnySpeedController, ConfigError> {
        let ts = sample_period_s;
        Ok(match kind {
            ControllerKind::Pi => {
                Pi::with_sample_period(PiConfig { limit, ..self.pi }, motor, ts)?.into()
            }
            ControllerKind::PEso => PEso::with_sample_period(
                PEsoConfig {
                    limit,
                    ..self.p_eso
                },
                motor,
                ts,
            )?
            .into(),
            ControllerKind::FtcFtdo => FtcFtdo::with_sample_period(
                FtcFtdoConfig {
                    limit,
                    ..self.ftc_ftdo
                },
                motor,
                ts,
            )?
            .into(),
            ControllerKind::FtcFtdoPlus => FtcFtdoPlus::with_sample_period(
                FtcFtdoPlusConfig {
                    limit,
                    ..self.ftc_ftdo_plus
                },
                motor,
                ts,
            )?
            .into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::speed::{Handover, SpeedController, SpeedLoopInput};
    use pmsm_core::SAMPLE_PERIOD_S;

    #[test]
    fn the_switch_tour_makes_every_ordered_pair_once_from_the_default() {
        let mut from = ControllerKind::FtcFtdo;
        let index = |k: ControllerKind| ControllerKind::ALL.iter().position(|&a| a == k).unwrap();
        let mut made = [[false; 4]; 4];
        for to in ControllerKind::SWITCH_TOUR {
            assert_ne!(from, to, "a switch changes the controller");
            let pair = &mut made[index(from)][index(to)];
            assert!(!*pair, "{from:?} -> {to:?} twice");
            *pair = true;
            from = to;
        }
        // 12 distinct ordered pairs of 4 controllers without self-pairs:
        // every one of them.
        assert_eq!(ControllerKind::SWITCH_TOUR.len(), 4 * 3);
        assert_eq!(from, ControllerKind::FtcFtdo);
    }

    #[test]
    fn names_round_trip_and_every_kind_builds_with_the_given_limit() {
        for kind in ControllerKind::ALL {
            let name = kind.key();
            assert_eq!(name.parse::<ControllerKind>(), Ok(kind));
            let c = SpeedGains::default()
                .build(
                    kind,
                    &MotorParams::PAPER_TABLE1,
                    SAMPLE_PERIOD_S,
                    TorqueLimit { max_nm: 2.5 },
                )
                .unwrap();
            assert_eq!(c.limit(), TorqueLimit { max_nm: 2.5 });
            assert!(!c.name().is_empty());
        }
        for bad in ["", "PI", "ftc", "ftc-ftdo+", " pi"] {
            assert_eq!(bad.parse::<ControllerKind>(), Err(UnknownController));
        }
    }

    #[test]
    fn a_preset_controller_goes_on_with_the_torque_it_took_over() {
        // Steady state at 100 rad/s against a load that takes 1.5 N m:
        // every controller, preset from it, asks for about that torque.
        let m = MotorParams::PAPER_TABLE1;
        let te = 1.5;
        let handover = Handover {
            omega_meas_rad_s: 100.0,
            omega_ref_rad_s: 100.0,
            torque_ref_nm: te,
            steady_torque_ref_nm: te,
            disturbance_rad_s2: -te / m.j_kg_m2,
        };
        let input = SpeedLoopInput {
            omega_ref_rad_s: 100.0,
            omega_ref_dot_rad_s2: 0.0,
            omega_meas_rad_s: 100.0,
        };
        for kind in ControllerKind::ALL {
            let mut c = SpeedGains::default()
                .build(kind, &m, SAMPLE_PERIOD_S, TorqueLimit::PROJECT)
                .unwrap();
            let fresh = c.clone().step(&input);
            c.preset(&handover);
            assert_eq!(c.kind(), kind);
            for k in 0..20 {
                let out = c.step(&input);
                assert!((out - te).abs() < 0.05 * te, "{kind}, step {k}: {out} N m");
            }
            assert!(
                (fresh - te).abs() > 0.5,
                "{kind}: a fresh one would bump ({fresh})"
            );
            // Nonsense leaves it reset, not poisoned.
            c.preset(&Handover {
                torque_ref_nm: f64::NAN,
                ..handover
            });
            assert!(c.step(&input).is_finite());
        }
    }

    #[test]
    fn bad_gains_are_an_error_not_a_panic() {
        let mut gains = SpeedGains::default();
        gains.pi.kp = -1.0;
        let r = gains.build(
            ControllerKind::Pi,
            &MotorParams::PAPER_TABLE1,
            SAMPLE_PERIOD_S,
            TorqueLimit::PROJECT,
        );
        assert!(r.is_err());
    }
}
