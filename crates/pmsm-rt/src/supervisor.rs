//! Fault supervision, in one pure place: which fault conditions are
//! present in a period (the *active* set), which limits act now (the
//! non-latching warnings), and the snapshot of the signals kept when a
//! fault latches. The loop feeds it one [`Signals`] per period and trips
//! on what it answers; docs/faults.md has the table.
//!
//! No allocation, no lock, no log: it runs in the period.

use crate::state::FaultCode;
use core::time::Duration;

/// A set of fault codes: bit `code - 1` of a u32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FaultSet(pub u32);

impl FaultSet {
    /// No fault.
    pub const EMPTY: FaultSet = FaultSet(0);

    /// Adds `code`.
    pub fn insert(&mut self, code: FaultCode) {
        self.0 |= code.bit();
    }

    /// Whether `code` is in the set.
    pub fn contains(self, code: FaultCode) -> bool {
        self.0 & code.bit() != 0
    }

    /// No code in the set.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The lowest code in the set.
    pub fn first(self) -> Option<FaultCode> {
        self.iter().next()
    }

    /// The codes in the set, in order. An empty set, the loop's every
    /// period, walks no code.
    pub fn iter(self) -> impl Iterator<Item = FaultCode> {
        let codes: &'static [FaultCode] = if self.is_empty() {
            &[]
        } else {
            &FaultCode::ALL
        };
        codes.iter().copied().filter(move |c| self.contains(*c))
    }
}

/// A limit acting now (non-latching): bit of a [`Warnings`] mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Warning {
    /// The torque reference is at the speed controller's torque limit.
    TorqueLimit = 0,
    /// A phase current above `FaultLimits::current_warning_a`.
    CurrentLimit = 1,
    /// The speed set-point at `RtConfig::max_speed_rpm`.
    SpeedLimit = 2,
    /// The back-EMF uses more than 95 % of what the DC bus can oppose
    /// (`|omega_e| |psi_s|` against `Vdc / sqrt 3`).
    VoltageLimit = 3,
    /// The CAN controller is error-passive (code 17 in docs/faults.md).
    CanErrorPassive = 4,
}

impl Warning {
    /// Every warning, in bit order.
    pub const ALL: [Warning; 5] = [
        Warning::TorqueLimit,
        Warning::CurrentLimit,
        Warning::SpeedLimit,
        Warning::VoltageLimit,
        Warning::CanErrorPassive,
    ];

    /// Its bit in a [`Warnings`] mask.
    pub fn bit(self) -> u32 {
        1 << self as u8
    }

    /// A short name: `torque-limit`, `current-limit`, `speed-limit`,
    /// `voltage-limit`, `can-error-passive`.
    pub fn name(self) -> &'static str {
        match self {
            Warning::TorqueLimit => "torque-limit",
            Warning::CurrentLimit => "current-limit",
            Warning::SpeedLimit => "speed-limit",
            Warning::VoltageLimit => "voltage-limit",
            Warning::CanErrorPassive => "can-error-passive",
        }
    }
}

/// The limits acting now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Warnings(pub u32);

impl Warnings {
    /// Whether `w` is set.
    pub fn contains(self, w: Warning) -> bool {
        self.0 & w.bit() != 0
    }

    fn set(&mut self, w: Warning, on: bool) {
        if on {
            self.0 |= w.bit();
        }
    }
}

/// Where the supervisor trips (part of `RtConfig`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultLimits {
    /// DC-bus over-voltage above this, V.
    pub dc_bus_max_v: f64,
    /// DC-bus under-voltage below this, V.
    pub dc_bus_min_v: f64,
    /// Over-current: a phase current magnitude above this, A.
    pub max_current_a: f64,
    /// The current-limit warning above this, A.
    pub current_warning_a: f64,
    /// Over-speed: the speed estimate's magnitude above this, rpm.
    pub over_speed_rpm: f64,
    /// Tracking error: `|reference - speed|` above this ...
    pub tracking_error_rpm: f64,
    /// ... for this long, with the gates on.
    pub tracking_error_time: Duration,
    /// Feedback invalid: the flux estimate above this (or not a number), Wb.
    pub max_flux_wb: f64,
    /// Deadline misses: this many periods in a row that woke a whole
    /// period late or more.
    pub max_consecutive_overruns: u32,
    /// Command watchdog: no client command for this long with the gates
    /// on is a fault. `None`: off.
    pub command_watchdog: Option<Duration>,
}

impl Default for FaultLimits {
    /// For the paper's motor (Table 1) on a 311 V bus: the drive's limits
    /// with room above what the paper's scenarios reach (`pmsm-experiment`
    /// runs them without a trip).
    fn default() -> Self {
        FaultLimits {
            dc_bus_max_v: 400.0,
            dc_bus_min_v: 200.0,
            max_current_a: 25.0,
            current_warning_a: 20.0,
            over_speed_rpm: 3600.0,
            tracking_error_rpm: 500.0,
            tracking_error_time: Duration::from_millis(250),
            max_flux_wb: 0.5,
            max_consecutive_overruns: 20,
            command_watchdog: None,
        }
    }
}

impl FaultLimits {
    /// Checks the limits; the reason of the first one out of range.
    pub fn validate(&self) -> Result<(), &'static str> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(self.dc_bus_max_v)
            && self.dc_bus_min_v.is_finite()
            && (0.0..self.dc_bus_max_v).contains(&self.dc_bus_min_v))
        {
            return Err("fault limits: need 0 <= dc_bus_min_v < dc_bus_max_v, finite");
        }
        if !(pos(self.max_current_a) && pos(self.current_warning_a)) {
            return Err("fault limits: max_current_a and current_warning_a must be positive");
        }
        if !(pos(self.over_speed_rpm) && pos(self.tracking_error_rpm) && pos(self.max_flux_wb)) {
            return Err(
                "fault limits: over_speed_rpm, tracking_error_rpm and max_flux_wb must be positive",
            );
        }
        if self.max_consecutive_overruns == 0 {
            return Err("fault limits: max_consecutive_overruns must be at least 1");
        }
        if self.command_watchdog.is_some_and(|d| d.is_zero()) {
            return Err("fault limits: command_watchdog must be positive (None: off)");
        }
        Ok(())
    }
}

/// What the supervisor sees of one period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Signals {
    /// The gates were on this period (Running, QuickStop).
    pub gates_on: bool,
    /// The DC bus, V (the drive's last DriveStatus).
    pub dc_bus_v: f64,
    /// Phase currents of this period's Feedback, A (`None`: none arrived).
    pub currents_a: Option<(f64, f64)>,
    /// The controller's output of this period, if it decided one.
    pub output: Option<OutputSignals>,
    /// The speed reference, rpm.
    pub speed_ref_rpm: f64,
    /// The speed set-point is at the command limit.
    pub setpoint_at_limit: bool,
    /// The speed controller's torque limit, N m.
    pub torque_limit_nm: f64,
    /// The period woke a whole period late or more.
    pub overrun: bool,
    /// Periods since the last client command.
    pub periods_since_command: u64,
    /// Lost Feedbacks in a row, and the number that trips.
    pub consecutive_lost: u32,
    /// The drive's heartbeat has been silent longer than its timeout.
    pub heartbeat_silent: bool,
    /// Periods in a row with a bus error of each class, and the number
    /// that trips.
    pub bus_error_periods: u32,
    /// Of those, periods in a row with a refused send (full queue).
    pub tx_full_periods: u32,
    /// The interface is down (the last send or receive said ENETDOWN).
    pub interface_down: bool,
    /// The CAN controller is bus-off.
    pub bus_off: bool,
    /// The CAN controller is error-passive (a warning).
    pub error_passive: bool,
    /// The bus was closed.
    pub bus_closed: bool,
    /// The drive's last DriveStatus has a hardware fault flag set.
    pub drive_hardware: bool,
}

/// The controller's estimates the supervisor checks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OutputSignals {
    /// Speed estimate, rpm.
    pub speed_rpm: f64,
    /// Torque estimate Te, N m.
    pub torque_nm: f64,
    /// Torque reference Te*, N m.
    pub torque_ref_nm: f64,
    /// Stator flux estimate |psi_s|, Wb.
    pub flux_wb: f64,
    /// Electrical speed estimate, rad/s.
    pub omega_e_rad_s: f64,
}

/// What the supervisor found in a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Findings {
    /// The fault conditions present now (trip on any of them; a clear
    /// waits until it is empty).
    pub active: FaultSet,
    /// The limits acting now.
    pub warnings: Warnings,
}

/// The signals at the instant a fault latched.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultSnapshot {
    /// The period it latched in.
    pub period: u64,
    /// Speed estimate, rpm.
    pub speed_rpm: f64,
    /// Speed reference, rpm.
    pub speed_ref_rpm: f64,
    /// Phase current a of the last Feedback, A.
    pub i_a_a: f64,
    /// Phase current b of the last Feedback, A.
    pub i_b_a: f64,
    /// Torque estimate Te, N m.
    pub torque_nm: f64,
    /// Torque reference Te*, N m.
    pub torque_ref_nm: f64,
    /// Stator flux estimate |psi_s|, Wb.
    pub flux_wb: f64,
    /// DC bus, V.
    pub dc_bus_v: f64,
}

/// The first fault since the last clear and what the drive was doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstFault {
    /// Its code.
    pub code: FaultCode,
    /// The signals when it latched.
    pub snapshot: FaultSnapshot,
}

/// The loop's fault record between periods.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FaultRecord {
    /// Conditions present in the last period.
    pub active: FaultSet,
    /// Every fault tripped since the last clear.
    pub latched: FaultSet,
    /// The limits acting in the last period.
    pub warnings: Warnings,
    /// The first fault since the last clear.
    pub first: Option<FirstFault>,
}

/// The supervisor's memory between periods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    limits: FaultLimits,
    tracking_limit_periods: u64,
    command_watchdog_periods: Option<u64>,
    max_consecutive_lost: u32,
    max_bus_error_periods: u32,
    tracking_periods: u64,
    consecutive_overruns: u32,
}

/// sqrt(3): the phase voltage a DC bus opposes is `Vdc / sqrt 3`.
const SQRT_3: f64 = 1.732_050_807_568_877_2;

impl Supervisor {
    /// A supervisor for `limits` at `period` (the time limits are counted
    /// in periods), tripping lost feedback after `max_consecutive_lost`
    /// and bus errors after `max_bus_error_periods` periods in a row.
    pub fn new(
        limits: FaultLimits,
        period: Duration,
        max_consecutive_lost: u32,
        max_bus_error_periods: u32,
    ) -> Supervisor {
        let periods = |d: Duration| crate::config::whole_periods(d, period);
        Supervisor {
            limits,
            tracking_limit_periods: periods(limits.tracking_error_time).max(1),
            command_watchdog_periods: limits.command_watchdog.map(|d| periods(d).max(1)),
            max_consecutive_lost,
            max_bus_error_periods,
            tracking_periods: 0,
            consecutive_overruns: 0,
        }
    }

    /// The limits it checks.
    pub fn limits(&self) -> &FaultLimits {
        &self.limits
    }

    /// The fault conditions and warnings of a period.
    pub fn check(&mut self, s: &Signals) -> Findings {
        let l = &self.limits;
        let mut active = FaultSet::EMPTY;
        let mut warnings = Warnings::default();
        let mut set = |code: FaultCode, on: bool| {
            if on {
                active.insert(code);
            }
        };
        set(FaultCode::DcBusOverVoltage, s.dc_bus_v > l.dc_bus_max_v);
        set(FaultCode::DcBusUnderVoltage, s.dc_bus_v < l.dc_bus_min_v);
        if let Some((i_a, i_b)) = s.currents_a {
            let peak_a = phase_peak_a(i_a, i_b);
            set(
                FaultCode::FeedbackInvalid,
                !(i_a.is_finite() && i_b.is_finite()),
            );
            set(FaultCode::OverCurrent, peak_a > l.max_current_a);
            warnings.set(Warning::CurrentLimit, peak_a > l.current_warning_a);
        }
        if let Some(o) = s.output.filter(|_| s.gates_on) {
            let finite = o.speed_rpm.is_finite()
                && o.torque_nm.is_finite()
                && o.torque_ref_nm.is_finite()
                && o.flux_wb.is_finite();
            set(
                FaultCode::FeedbackInvalid,
                !finite || o.flux_wb > l.max_flux_wb,
            );
            set(FaultCode::OverSpeed, o.speed_rpm.abs() > l.over_speed_rpm);
            let off = (s.speed_ref_rpm - o.speed_rpm).abs() > l.tracking_error_rpm;
            self.tracking_periods = if off { self.tracking_periods + 1 } else { 0 };
            warnings.set(
                Warning::TorqueLimit,
                o.torque_ref_nm.abs() >= s.torque_limit_nm,
            );
            warnings.set(
                Warning::VoltageLimit,
                o.omega_e_rad_s.abs() * o.flux_wb > 0.95 * s.dc_bus_v / SQRT_3,
            );
        } else if !s.gates_on {
            self.tracking_periods = 0;
        }
        set(
            FaultCode::SpeedTrackingError,
            s.gates_on && self.tracking_periods >= self.tracking_limit_periods,
        );
        self.consecutive_overruns = if s.overrun {
            self.consecutive_overruns.saturating_add(1)
        } else {
            0
        };
        set(
            FaultCode::DeadlineMisses,
            self.consecutive_overruns >= l.max_consecutive_overruns,
        );
        set(
            FaultCode::CommandWatchdog,
            s.gates_on
                && self
                    .command_watchdog_periods
                    .is_some_and(|n| s.periods_since_command >= n),
        );
        set(
            FaultCode::LostFeedback,
            s.consecutive_lost >= self.max_consecutive_lost,
        );
        set(FaultCode::HeartbeatLost, s.heartbeat_silent);
        let tx_overrun = s.tx_full_periods >= self.max_bus_error_periods;
        set(FaultCode::TxOverrun, tx_overrun);
        set(
            FaultCode::BusErrors,
            !tx_overrun && s.bus_error_periods >= self.max_bus_error_periods,
        );
        set(FaultCode::InterfaceDown, s.interface_down);
        set(FaultCode::CanBusOff, s.bus_off);
        set(FaultCode::BusClosed, s.bus_closed);
        set(FaultCode::DriveHardware, s.drive_hardware);
        warnings.set(Warning::SpeedLimit, s.setpoint_at_limit);
        warnings.set(Warning::CanErrorPassive, s.error_passive);
        Findings { active, warnings }
    }
}

/// The largest phase current magnitude of a balanced set (`i_c = -i_a -
/// i_b`), A.
fn phase_peak_a(i_a: f64, i_b: f64) -> f64 {
    let i_c = -i_a - i_b;
    i_a.abs().max(i_b.abs()).max(i_c.abs())
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_micros(50);

    fn supervisor() -> Supervisor {
        Supervisor::new(FaultLimits::default(), PERIOD, 20, 20)
    }

    fn running() -> Signals {
        Signals {
            gates_on: true,
            dc_bus_v: 311.0,
            currents_a: Some((1.0, -0.5)),
            output: Some(OutputSignals {
                speed_rpm: 1000.0,
                torque_nm: 0.5,
                torque_ref_nm: 0.5,
                flux_wb: 0.09,
                omega_e_rad_s: 419.0,
            }),
            speed_ref_rpm: 1000.0,
            torque_limit_nm: 4.0,
            ..Signals::default()
        }
    }

    #[test]
    fn a_healthy_period_has_no_fault_and_no_warning() {
        let f = supervisor().check(&running());
        assert_eq!(f, Findings::default());
        assert!(FaultLimits::default().validate().is_ok());
    }

    #[test]
    fn each_limit_is_its_own_code() {
        let mut sv = supervisor();
        let cases: [(FaultCode, Signals); 6] = [
            (
                FaultCode::DcBusOverVoltage,
                Signals {
                    dc_bus_v: 420.0,
                    ..running()
                },
            ),
            (
                FaultCode::DcBusUnderVoltage,
                Signals {
                    dc_bus_v: 100.0,
                    ..running()
                },
            ),
            (
                FaultCode::OverCurrent,
                // i_c = -30 A.
                Signals {
                    currents_a: Some((15.0, 15.0)),
                    ..running()
                },
            ),
            (
                FaultCode::FeedbackInvalid,
                Signals {
                    currents_a: Some((f64::NAN, 0.0)),
                    ..running()
                },
            ),
            (
                FaultCode::OverSpeed,
                Signals {
                    output: Some(OutputSignals {
                        speed_rpm: -3700.0,
                        ..running().output.unwrap()
                    }),
                    speed_ref_rpm: -3700.0,
                    ..running()
                },
            ),
            (
                FaultCode::FeedbackInvalid,
                Signals {
                    output: Some(OutputSignals {
                        flux_wb: 0.8,
                        ..running().output.unwrap()
                    }),
                    ..running()
                },
            ),
        ];
        for (code, s) in cases {
            let f = sv.check(&s);
            assert_eq!(f.active.first(), Some(code), "{s:?}");
            assert_eq!(f.active.iter().count(), 1, "{:?}", f.active);
        }
    }

    #[test]
    fn tracking_error_and_deadline_misses_need_their_run() {
        let mut sv = supervisor();
        let off = Signals {
            speed_ref_rpm: 2000.0,
            ..running()
        };
        // 250 ms = 5000 periods.
        for _ in 0..4999 {
            assert!(sv.check(&off).active.is_empty());
        }
        assert_eq!(
            sv.check(&off).active.first(),
            Some(FaultCode::SpeedTrackingError)
        );
        // Back on track: the run restarts.
        assert!(sv.check(&running()).active.is_empty());
        assert!(sv.check(&off).active.is_empty());
        let late = Signals {
            overrun: true,
            ..running()
        };
        for _ in 0..19 {
            assert!(sv.check(&late).active.is_empty());
        }
        assert_eq!(
            sv.check(&late).active.first(),
            Some(FaultCode::DeadlineMisses)
        );
        assert!(sv.check(&running()).active.is_empty());
    }

    #[test]
    fn the_command_watchdog_runs_only_when_configured_and_the_gates_are_on() {
        let quiet = Signals {
            periods_since_command: 1_000_000,
            ..running()
        };
        assert!(supervisor().check(&quiet).active.is_empty());
        let limits = FaultLimits {
            command_watchdog: Some(Duration::from_millis(100)),
            ..FaultLimits::default()
        };
        let mut sv = Supervisor::new(limits, PERIOD, 20, 20);
        let at = |n| Signals {
            periods_since_command: n,
            ..running()
        };
        assert!(sv.check(&at(1999)).active.is_empty());
        assert_eq!(
            sv.check(&at(2000)).active.first(),
            Some(FaultCode::CommandWatchdog)
        );
        let off = Signals {
            gates_on: false,
            ..at(5000)
        };
        assert!(sv.check(&off).active.is_empty());
    }

    #[test]
    fn bus_classes_and_communication() {
        let mut sv = supervisor();
        let s = |f: fn(&mut Signals)| {
            let mut s = running();
            f(&mut s);
            s
        };
        let found = |sv: &mut Supervisor, x: Signals| sv.check(&x).active.first();
        assert_eq!(
            found(&mut sv, s(|s| s.interface_down = true)),
            Some(FaultCode::InterfaceDown)
        );
        assert_eq!(
            found(&mut sv, s(|s| s.bus_off = true)),
            Some(FaultCode::CanBusOff)
        );
        // A full transmit queue is its own class, not generic bus errors.
        let tx = s(|s| {
            s.tx_full_periods = 20;
            s.bus_error_periods = 20;
        });
        assert_eq!(sv.check(&tx).active, {
            let mut f = FaultSet::EMPTY;
            f.insert(FaultCode::TxOverrun);
            f
        });
        assert_eq!(
            found(&mut sv, s(|s| s.bus_error_periods = 20)),
            Some(FaultCode::BusErrors)
        );
        assert_eq!(
            found(&mut sv, s(|s| s.consecutive_lost = 20)),
            Some(FaultCode::LostFeedback)
        );
        assert_eq!(
            found(&mut sv, s(|s| s.heartbeat_silent = true)),
            Some(FaultCode::HeartbeatLost)
        );
        let passive = sv.check(&s(|s| s.error_passive = true));
        assert!(passive.active.is_empty());
        assert!(passive.warnings.contains(Warning::CanErrorPassive));
    }

    #[test]
    fn warnings_say_which_limit_acts() {
        let mut sv = supervisor();
        let at_limit = Signals {
            output: Some(OutputSignals {
                torque_ref_nm: -4.0,
                omega_e_rad_s: 4000.0,
                ..running().output.unwrap()
            }),
            currents_a: Some((21.0, -10.0)),
            setpoint_at_limit: true,
            ..running()
        };
        let f = sv.check(&at_limit);
        assert!(f.active.is_empty());
        for w in [
            Warning::TorqueLimit,
            Warning::CurrentLimit,
            Warning::SpeedLimit,
            Warning::VoltageLimit,
        ] {
            assert!(f.warnings.contains(w), "{}", w.name());
        }
        assert!(!f.warnings.contains(Warning::CanErrorPassive));
    }

    #[test]
    fn bad_limits_are_refused() {
        let d = FaultLimits::default();
        for bad in [
            FaultLimits {
                dc_bus_min_v: 500.0,
                ..d
            },
            FaultLimits {
                max_current_a: f64::NAN,
                ..d
            },
            FaultLimits {
                max_consecutive_overruns: 0,
                ..d
            },
            FaultLimits {
                command_watchdog: Some(Duration::ZERO),
                ..d
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
