//! The drive's own protection: its trips (over-current, DC-bus window,
//! over-speed, command timeout), the latch, the safe reaction, the reset,
//! and the injected faults of tests and the command line.
//!
//! A trip latches its fault bit and puts the inverter in the configured
//! safe state at once (the Command that saw it answers with enabled = 0).
//! Only a Command with its fault-reset bit clears the latch, and only for
//! the bits whose cause is gone: enable alone clears nothing, so a stale
//! enabled Command cannot run the motor again after a trip.

use pmsm_plant::InverterCommand;
use pmsm_protocol::FaultFlags;

/// What the drive does when its command timeout expires.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SafeReaction {
    /// Pulse inhibit: the motor coasts on friction and load.
    #[default]
    GatesOff,
    /// Short-circuit brake: V0 (all low-side switches on) until the reset;
    /// the motor brakes with its own back-EMF (where coasting is unsafe,
    /// e.g. a hanging load).
    Brake,
}

/// The drive's trip levels and its timeout reaction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProtectionConfig {
    /// Over-current trip: a phase current magnitude above this, A.
    pub max_current_a: f64,
    /// DC-bus window: below this, V ...
    pub dc_bus_min_v: f64,
    /// ... or above this, V, is a DC-bus trip.
    pub dc_bus_max_v: f64,
    /// Over-speed trip above this rotor speed, rpm.
    pub over_speed_rpm: f64,
    /// The safe state after the command timeout (the watchdog). The other
    /// trips always turn the gates off.
    pub timeout_reaction: SafeReaction,
}

impl Default for ProtectionConfig {
    /// Above the controller's own limits (`pmsm_rt::FaultLimits`), so the
    /// controller trips first where it can see the cause.
    fn default() -> Self {
        ProtectionConfig {
            max_current_a: 30.0,
            dc_bus_min_v: 180.0,
            dc_bus_max_v: 420.0,
            over_speed_rpm: 4000.0,
            timeout_reaction: SafeReaction::GatesOff,
        }
    }
}

impl ProtectionConfig {
    /// The reason of the first level out of range.
    pub fn validate(&self) -> Result<(), &'static str> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.max_current_a) {
            return Err("protection: max_current_a must be positive and finite");
        }
        if !(self.dc_bus_min_v.is_finite()
            && self.dc_bus_min_v >= 0.0
            && pos(self.dc_bus_max_v)
            && self.dc_bus_min_v < self.dc_bus_max_v)
        {
            return Err("protection: need 0 <= dc_bus_min_v < dc_bus_max_v, finite");
        }
        if !pos(self.over_speed_rpm) {
            return Err("protection: over_speed_rpm must be positive and finite");
        }
        Ok(())
    }
}

/// Faults injected into a run (tests, `pmsm-emu --inject-*`), by the
/// run's Command count (period).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultInjection {
    /// The drive's current comparator sees a short (1.5 times the trip
    /// level) at this period.
    pub over_current_at_period: Option<u64>,
    /// The DC bus measures `volts` from `from_period` for `periods`.
    pub dc_bus: Option<DcBusInjection>,
}

/// A DC-bus excursion: from `from_period` the bus moves towards `volts`
/// at [`DC_BUS_SLEW_V_PER_PERIOD`], holds there, and after `periods`
/// moves back at the same rate (a DC link's capacitor cannot jump).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcBusInjection {
    /// First period of the excursion.
    pub from_period: u64,
    /// How many periods it moves towards and holds `volts`.
    pub periods: u64,
    /// The bus voltage it moves to, V.
    pub volts: f64,
}

/// How fast an injected DC-bus excursion moves: 0.2 V per period (4000 V/s,
/// 80 V per 20 ms DriveStatus interval: a 2 mF link with 8 A), slower than
/// the controller's plausibility limit on DriveStatus.
pub const DC_BUS_SLEW_V_PER_PERIOD: f64 = 0.2;

/// `from` moved towards `to` by at most `periods * DC_BUS_SLEW_V_PER_PERIOD`.
fn slew(from: f64, to: f64, periods: u64) -> f64 {
    let step = periods as f64 * DC_BUS_SLEW_V_PER_PERIOD;
    if (to - from).abs() <= step {
        to
    } else {
        from + step.copysign(to - from)
    }
}

impl FaultInjection {
    /// The reason of the first value out of range.
    pub fn validate(&self) -> Result<(), &'static str> {
        if let Some(d) = self.dc_bus {
            if !(d.volts.is_finite() && (0.0..=6000.0).contains(&d.volts)) || d.periods == 0 {
                return Err("inject dc bus: volts must be 0 ..= 6000 and periods at least 1");
            }
        }
        Ok(())
    }

    /// The DC bus the drive measures in `period`, given the true `dc_bus_v`.
    pub fn dc_bus_v(&self, period: u64, dc_bus_v: f64) -> f64 {
        let Some(d) = self.dc_bus else {
            return dc_bus_v;
        };
        if period < d.from_period {
            return dc_bus_v;
        }
        let end = d.from_period.saturating_add(d.periods);
        if period < end {
            return slew(dc_bus_v, d.volts, period - d.from_period);
        }
        let held = slew(dc_bus_v, d.volts, d.periods);
        slew(held, dc_bus_v, period - end)
    }

    /// The phase current peak the comparator sees in `period`, A.
    fn current_peak_a(&self, period: u64, measured_a: f64, trip_a: f64) -> f64 {
        if self.over_current_at_period == Some(period) {
            measured_a.max(1.5 * trip_a)
        } else {
            measured_a
        }
    }
}

/// What the protection measures in a period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    /// The run's period (its Command count).
    pub period: u64,
    /// Phase currents, A.
    pub i_a_a: f64,
    /// Phase current b, A.
    pub i_b_a: f64,
    /// Rotor speed, rpm.
    pub speed_rpm: f64,
    /// DC bus (as injected), V.
    pub dc_bus_v: f64,
}

/// The latch and the checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Protection {
    cfg: ProtectionConfig,
    inject: FaultInjection,
    latched: FaultFlags,
    /// Causes present at the last check.
    present: FaultFlags,
}

/// The latching trips: over-current, DC bus, over-speed, watchdog (the
/// protocol's [`FaultFlags::LATCHED`], what Feedback's fault bit reports).
const LATCHING: FaultFlags = FaultFlags::LATCHED;

impl Protection {
    /// Nothing latched.
    pub fn new(cfg: ProtectionConfig, inject: FaultInjection) -> Protection {
        Protection {
            cfg,
            inject,
            latched: FaultFlags::NONE,
            present: FaultFlags::NONE,
        }
    }

    /// The faults latched (reported in DriveStatus and Heartbeat until a
    /// reset clears them).
    pub fn latched(&self) -> FaultFlags {
        self.latched
    }

    /// A fault is latched: the inverter stays in its safe state.
    pub fn tripped(&self) -> bool {
        !self.latched.is_empty()
    }

    /// The watchdog is latched.
    pub fn watchdog_tripped(&self) -> bool {
        self.latched.contains(FaultFlags::WATCHDOG)
    }

    /// The injections of this run.
    pub fn injection(&self) -> &FaultInjection {
        &self.inject
    }

    /// The inverter's state while a fault is latched: the brake only for
    /// a timeout alone with `SafeReaction::Brake`, else gates off.
    pub fn safe_command(&self) -> InverterCommand {
        let only_timeout = self.latched == FaultFlags::WATCHDOG;
        if only_timeout && self.cfg.timeout_reaction == SafeReaction::Brake {
            InverterCommand::Vector(pmsm_core::VoltageVector::V0)
        } else {
            InverterCommand::GatesOff
        }
    }

    /// Latches the command timeout.
    pub fn trip_watchdog(&mut self) {
        self.latched.insert(FaultFlags::WATCHDOG);
    }

    /// Checks a period's measurements; returns the bits newly latched
    /// (empty: no trip).
    pub fn check(&mut self, m: &Measured) -> FaultFlags {
        let present = self.causes(m);
        self.present = present;
        let new = FaultFlags::from_bits(present.bits() & !self.latched.bits())
            .unwrap_or(FaultFlags::NONE);
        self.latched.insert(present);
        new
    }

    /// The trip causes present in `m`.
    fn causes(&self, m: &Measured) -> FaultFlags {
        let i_c = -m.i_a_a - m.i_b_a;
        // A current the sensor cannot read is an over-current.
        let measured_a = if m.i_a_a.is_finite() && m.i_b_a.is_finite() {
            m.i_a_a.abs().max(m.i_b_a.abs()).max(i_c.abs())
        } else {
            f64::INFINITY
        };
        let peak_a = self
            .inject
            .current_peak_a(m.period, measured_a, self.cfg.max_current_a);
        let mut present = FaultFlags::NONE;
        // Not a number counts as beyond the level.
        if peak_a.is_nan() || peak_a > self.cfg.max_current_a {
            present.insert(FaultFlags::OVER_CURRENT);
        }
        if !(self.cfg.dc_bus_min_v..=self.cfg.dc_bus_max_v).contains(&m.dc_bus_v) {
            present.insert(FaultFlags::DC_BUS);
        }
        if m.speed_rpm.is_nan() || m.speed_rpm.abs() > self.cfg.over_speed_rpm {
            present.insert(FaultFlags::OVER_SPEED);
        }
        present
    }

    /// A fault reset at the measurements `now`: clears the latched bits
    /// whose cause is gone (the watchdog's cause is gone: a valid Command
    /// carries the reset). Returns what stays latched.
    pub fn reset(&mut self, now: &Measured) -> FaultFlags {
        self.present = self.causes(now);
        let keep = self.latched.bits() & self.present.bits() & LATCHING.bits();
        self.latched = FaultFlags::from_bits(keep).unwrap_or(FaultFlags::NONE);
        self.latched
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calm(period: u64) -> Measured {
        Measured {
            period,
            i_a_a: 1.0,
            i_b_a: -0.5,
            speed_rpm: 1000.0,
            dc_bus_v: 311.0,
        }
    }

    #[test]
    fn each_trip_latches_its_bit_until_a_reset_with_the_cause_gone() {
        let mut p = Protection::new(ProtectionConfig::default(), FaultInjection::default());
        assert!(p.check(&calm(0)).is_empty());
        let hot = Measured {
            i_a_a: 31.0,
            ..calm(1)
        };
        assert_eq!(p.check(&hot), FaultFlags::OVER_CURRENT);
        assert!(p.tripped());
        assert_eq!(p.safe_command(), InverterCommand::GatesOff);
        // The cause is still there: the reset keeps it.
        assert_eq!(p.reset(&hot), FaultFlags::OVER_CURRENT);
        // Gone: still latched until the reset.
        assert!(p.check(&calm(2)).is_empty());
        assert!(p.tripped());
        assert_eq!(p.reset(&calm(2)), FaultFlags::NONE);
        for (m, flag) in [
            (
                Measured {
                    dc_bus_v: 150.0,
                    ..calm(3)
                },
                FaultFlags::DC_BUS,
            ),
            (
                Measured {
                    dc_bus_v: 450.0,
                    ..calm(3)
                },
                FaultFlags::DC_BUS,
            ),
            (
                Measured {
                    speed_rpm: -4100.0,
                    ..calm(3)
                },
                FaultFlags::OVER_SPEED,
            ),
            (
                Measured {
                    i_a_a: f64::NAN,
                    ..calm(3)
                },
                FaultFlags::OVER_CURRENT,
            ),
        ] {
            assert_eq!(p.check(&m), flag, "{m:?}");
            assert_eq!(p.reset(&m), flag, "{m:?}");
            assert_eq!(p.reset(&calm(4)), FaultFlags::NONE);
        }
    }

    #[test]
    fn the_timeout_brakes_only_when_configured_and_alone() {
        let cfg = ProtectionConfig {
            timeout_reaction: SafeReaction::Brake,
            ..ProtectionConfig::default()
        };
        let mut p = Protection::new(cfg, FaultInjection::default());
        p.trip_watchdog();
        assert_eq!(
            p.safe_command(),
            InverterCommand::Vector(pmsm_core::VoltageVector::V0)
        );
        p.check(&Measured {
            i_a_a: 40.0,
            ..calm(0)
        });
        assert_eq!(p.safe_command(), InverterCommand::GatesOff);
        assert_eq!(p.reset(&calm(1)), FaultFlags::NONE);
    }

    #[test]
    fn injections_act_in_their_window() {
        let inject = FaultInjection {
            over_current_at_period: Some(5),
            dc_bus: Some(DcBusInjection {
                from_period: 10,
                periods: 3,
                volts: 100.0,
            }),
        };
        assert!(inject.validate().is_ok());
        let mut p = Protection::new(ProtectionConfig::default(), inject);
        assert!(p.check(&calm(4)).is_empty());
        assert_eq!(p.check(&calm(5)), FaultFlags::OVER_CURRENT);
        // 0.2 V per period down from 311 V for 3 periods, then back.
        let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert_eq!(inject.dc_bus_v(9, 311.0), 311.0);
        assert!(near(inject.dc_bus_v(10, 311.0), 311.0));
        assert!(near(inject.dc_bus_v(12, 311.0), 310.6));
        assert!(near(inject.dc_bus_v(13, 311.0), 310.4));
        assert!(near(inject.dc_bus_v(15, 311.0), 310.8));
        assert_eq!(inject.dc_bus_v(1000, 311.0), 311.0);
        let deep = FaultInjection {
            dc_bus: Some(DcBusInjection {
                from_period: 0,
                periods: 10_000,
                volts: 150.0,
            }),
            ..FaultInjection::default()
        };
        assert_eq!(deep.dc_bus_v(9_999, 311.0), 150.0);
        let bad = FaultInjection {
            dc_bus: Some(DcBusInjection {
                from_period: 0,
                periods: 0,
                volts: 1.0,
            }),
            ..FaultInjection::default()
        };
        assert!(bad.validate().is_err());
        assert!(ProtectionConfig {
            dc_bus_min_v: 500.0,
            ..ProtectionConfig::default()
        }
        .validate()
        .is_err());
    }
}
