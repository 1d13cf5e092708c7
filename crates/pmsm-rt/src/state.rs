//! The drive state machine: the subset of CiA 402 (IEC 61800-7-201) that
//! the loop implements, as pure functions of the state and what happened.
//!
//! | command | Disabled | Ready | Running | QuickStop | Fault |
//! |---|---|---|---|---|---|
//! | enable | Running | Running | Running | refused | refused |
//! | disable | Disabled | Disabled | Ready | Ready | Fault |
//! | quick-stop | Disabled | Ready | QuickStop | QuickStop | Fault |
//! | clear-faults | Disabled | Ready | Running | QuickStop | Disabled |
//!
//! - `enable` from Disabled or Ready starts the drive (Running); from
//!   QuickStop it is refused until the stop has ended, and from Fault it is
//!   refused with the fault: `clear-faults` leads to Disabled only, never
//!   straight back to Running.
//! - `disable` turns the gates off: Running and QuickStop go to Ready,
//!   Ready to Disabled; in Fault it changes nothing.
//! - `quick-stop` ramps the speed reference to zero at the configured
//!   deceleration (the loop's job), then, once the motor is at standstill
//!   (`RtConfig::standstill_rpm` for `standstill_periods`), the drive goes
//!   to Disabled.
//! - A trip (docs/faults.md) puts any state but Fault into Fault with its
//!   code; the first fault is kept until cleared.
//! - While a fault's cause is present (its condition is *active*),
//!   `enable` and `clear-faults` are refused with it
//!   ([`Refusal::FaultActive`]): a clear succeeds only once no fault is
//!   active, and lands in Disabled.

use core::fmt;

/// The loop's state: the drive's CiA 402 state as the loop commands it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LoopState {
    /// Switch on disabled: not enabled since the start or since a fault was
    /// cleared; Commands carry enable = 0 (gates off).
    #[default]
    Disabled,
    /// Ready to switch on: disabled by a command or at the end of a quick
    /// stop; Commands carry enable = 0 (gates off).
    Ready,
    /// Operation enabled: the drive follows the controller.
    Running,
    /// Quick stop active: the controller ramps the speed to zero and holds
    /// it there; at standstill the drive goes to Disabled.
    QuickStop,
    /// Fault: gates off, latched until `clear-faults` (with
    /// `auto_reenable`, a lost-feedback fault clears itself on the next
    /// Feedback).
    Fault(FaultCode),
}

impl LoopState {
    /// The CiA 402 statusword (0x6041) of the state, with the bits this
    /// subset defines (ready to switch on, switched on, operation enabled,
    /// fault, quick stop, switch on disabled).
    pub fn statusword(self) -> u16 {
        match self {
            LoopState::Disabled => 0x0040,
            LoopState::Ready => 0x0021,
            LoopState::Running => 0x0027,
            LoopState::QuickStop => 0x0007,
            LoopState::Fault(_) => 0x0008,
        }
    }

    /// The state's name: `disabled`, `ready`, `running`, `quick-stop`,
    /// `fault`.
    pub fn name(self) -> &'static str {
        match self {
            LoopState::Disabled => "disabled",
            LoopState::Ready => "ready",
            LoopState::Running => "running",
            LoopState::QuickStop => "quick-stop",
            LoopState::Fault(_) => "fault",
        }
    }

    /// The latched fault, if any.
    pub fn fault(self) -> Option<FaultCode> {
        match self {
            LoopState::Fault(code) => Some(code),
            _ => None,
        }
    }

    /// The drive's gates are on and the controller runs (Running,
    /// QuickStop).
    pub fn gates_on(self) -> bool {
        matches!(self, LoopState::Running | LoopState::QuickStop)
    }
}

impl fmt::Display for LoopState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LoopState::Fault(code) => write!(f, "fault ({})", code.name()),
            s => f.write_str(s.name()),
        }
    }
}

/// Why the loop entered Fault (docs/faults.md has the table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum FaultCode {
    /// `max_consecutive_lost` Feedbacks in a row did not arrive.
    LostFeedback = 1,
    /// The drive's watchdog tripped (its DriveStatus counts a new trip): no
    /// valid Command reached it for its watchdog time.
    DriveWatchdog = 2,
    /// The drive reports a hardware fault (over-current, DC bus, over-speed).
    DriveHardware = 3,
    /// No heartbeat of the drive for `drive_heartbeat_timeout`.
    HeartbeatLost = 4,
    /// `max_bus_error_periods` periods in a row had a bus error (a receive
    /// error or a refused send) of no more specific class.
    BusErrors = 5,
    /// The bus was closed under the loop.
    BusClosed = 6,
    /// The DC bus above `FaultLimits::dc_bus_max_v`.
    DcBusOverVoltage = 7,
    /// The DC bus below `FaultLimits::dc_bus_min_v`.
    DcBusUnderVoltage = 8,
    /// A phase current beyond `FaultLimits::max_current_a`.
    OverCurrent = 9,
    /// The speed estimate beyond `FaultLimits::over_speed_rpm`.
    OverSpeed = 10,
    /// The speed off its reference by more than
    /// `FaultLimits::tracking_error_rpm` for `tracking_error_time`.
    SpeedTrackingError = 11,
    /// A Feedback's values, or the estimates built on them, out of range
    /// (a current or flux that no motor reaches, not a number).
    FeedbackInvalid = 12,
    /// `FaultLimits::max_consecutive_overruns` periods in a row woke late
    /// by a whole period or more.
    DeadlineMisses = 13,
    /// No client command for `FaultLimits::command_watchdog` while the
    /// gates were on.
    CommandWatchdog = 14,
    /// A configuration the loop or the drive cannot run (refused before
    /// anything starts).
    ConfigInvalid = 15,
    /// The CAN controller went bus-off.
    CanBusOff = 16,
    /// `max_bus_error_periods` periods in a row of sends refused with a
    /// full transmit queue (ENOBUFS).
    TxOverrun = 18,
    /// The CAN interface is down (ENETDOWN).
    InterfaceDown = 19,
    /// Two different frames claim one slot: a second Feedback for a period
    /// already answered, a DriveStatus repeating an accepted sequence.
    /// CAN has no authentication: one of them is not the drive's.
    ConflictingFrames = 21,
    /// A DriveStatus whose DC-bus voltage moved further from the last
    /// accepted one than the bus capacitance allows
    /// (`frame_check::DC_BUS_MAX_SLEW_V_PER_S`): forged or corrupt.
    DcBusImplausible = 22,
    /// The drive's Feedback says it has a latched fault (its `fault` bit).
    DriveReportedFault = 23,
    /// The drive's Feedback contradicts the Command it answers: not enabled
    /// while the loop commands enable (and no fault said why), or enabled
    /// while it commands the gates off.
    DriveEnableMismatch = 24,
    /// The drive announced a restart (a boot-up heartbeat, or a heartbeat
    /// counter that went back) while the loop ran it with the gates on: it
    /// lost its state under a running controller.
    DriveRestarted = 25,
}

impl FaultCode {
    /// Every code, in order.
    pub const ALL: [FaultCode; 23] = [
        FaultCode::LostFeedback,
        FaultCode::DriveWatchdog,
        FaultCode::DriveHardware,
        FaultCode::HeartbeatLost,
        FaultCode::BusErrors,
        FaultCode::BusClosed,
        FaultCode::DcBusOverVoltage,
        FaultCode::DcBusUnderVoltage,
        FaultCode::OverCurrent,
        FaultCode::OverSpeed,
        FaultCode::SpeedTrackingError,
        FaultCode::FeedbackInvalid,
        FaultCode::DeadlineMisses,
        FaultCode::CommandWatchdog,
        FaultCode::ConfigInvalid,
        FaultCode::CanBusOff,
        FaultCode::TxOverrun,
        FaultCode::InterfaceDown,
        FaultCode::ConflictingFrames,
        FaultCode::DcBusImplausible,
        FaultCode::DriveReportedFault,
        FaultCode::DriveEnableMismatch,
        FaultCode::DriveRestarted,
    ];

    /// The number of the code (docs/faults.md).
    pub fn code(self) -> u16 {
        self as u16
    }

    /// The code's bit in a [`crate::FaultSet`]: bit `code - 1`.
    pub fn bit(self) -> u32 {
        1 << (self.code() - 1)
    }

    /// The code for a number.
    pub fn from_code(code: u16) -> Option<FaultCode> {
        FaultCode::ALL.into_iter().find(|c| c.code() == code)
    }

    /// A short name: `lost-feedback`, `drive-watchdog`, `drive-hardware`,
    /// `heartbeat-lost`, `bus-errors`, `bus-closed`, `dc-bus-over-voltage`,
    /// ... (docs/faults.md).
    pub fn name(self) -> &'static str {
        match self {
            FaultCode::LostFeedback => "lost-feedback",
            FaultCode::DriveWatchdog => "drive-watchdog",
            FaultCode::DriveHardware => "drive-hardware",
            FaultCode::HeartbeatLost => "heartbeat-lost",
            FaultCode::BusErrors => "bus-errors",
            FaultCode::BusClosed => "bus-closed",
            FaultCode::DcBusOverVoltage => "dc-bus-over-voltage",
            FaultCode::DcBusUnderVoltage => "dc-bus-under-voltage",
            FaultCode::OverCurrent => "over-current",
            FaultCode::OverSpeed => "over-speed",
            FaultCode::SpeedTrackingError => "speed-tracking-error",
            FaultCode::FeedbackInvalid => "feedback-invalid",
            FaultCode::DeadlineMisses => "deadline-misses",
            FaultCode::CommandWatchdog => "command-watchdog",
            FaultCode::ConfigInvalid => "config-invalid",
            FaultCode::CanBusOff => "can-bus-off",
            FaultCode::TxOverrun => "tx-overrun",
            FaultCode::InterfaceDown => "interface-down",
            FaultCode::ConflictingFrames => "conflicting-frames",
            FaultCode::DcBusImplausible => "dc-bus-implausible",
            FaultCode::DriveReportedFault => "drive-reported-fault",
            FaultCode::DriveEnableMismatch => "drive-enable-mismatch",
            FaultCode::DriveRestarted => "drive-restarted",
        }
    }

    /// What was detected, in one line.
    pub fn description(self) -> &'static str {
        match self {
            FaultCode::LostFeedback => "too many consecutive Feedbacks lost",
            FaultCode::DriveWatchdog => "the drive's watchdog tripped",
            FaultCode::DriveHardware => {
                "the drive reports over-current, a DC-bus fault or over-speed"
            }
            FaultCode::HeartbeatLost => "no heartbeat from the drive",
            FaultCode::BusErrors => "repeated bus errors",
            FaultCode::BusClosed => "the bus was closed",
            FaultCode::DcBusOverVoltage => "DC-bus voltage above its limit",
            FaultCode::DcBusUnderVoltage => "DC-bus voltage below its limit",
            FaultCode::OverCurrent => "a phase current above its limit",
            FaultCode::OverSpeed => "the speed above its limit",
            FaultCode::SpeedTrackingError => "the speed does not follow its reference",
            FaultCode::FeedbackInvalid => "Feedback values or estimates out of range",
            FaultCode::DeadlineMisses => "too many real-time deadlines missed in a row",
            FaultCode::CommandWatchdog => "no client command within the command watchdog",
            FaultCode::ConfigInvalid => "the configuration is invalid",
            FaultCode::CanBusOff => "the CAN controller is bus-off",
            FaultCode::TxOverrun => "the transmit queue stays full (ENOBUFS)",
            FaultCode::InterfaceDown => "the CAN interface is down",
            FaultCode::ConflictingFrames => {
                "two different frames for one period or sequence (duplicate or forged)"
            }
            FaultCode::DcBusImplausible => "a DC-bus voltage jump no bus capacitance allows",
            FaultCode::DriveReportedFault => "the drive's Feedback reports a latched fault",
            FaultCode::DriveEnableMismatch => "the drive's enabled state contradicts the Command",
            FaultCode::DriveRestarted => "the drive restarted while the loop ran it",
        }
    }

    /// The CiA 402 error code (object 0x603F) where one fits: 0x8100
    /// communication, 0x8110 CAN overrun, 0x8130 heartbeat (life guard),
    /// 0x8140 bus-off, 0x2310 output over-current, 0x3210/0x3220 DC-bus
    /// over/under-voltage, 0x8400 velocity speed controller, 0x7300
    /// sensor, 0x6010 software (watchdog), 0x6320 parameter error.
    pub fn cia402_error_code(self) -> Option<u16> {
        match self {
            FaultCode::LostFeedback => Some(0x8100),
            FaultCode::DriveWatchdog => Some(0x8100),
            FaultCode::DriveHardware => None,
            FaultCode::HeartbeatLost => Some(0x8130),
            FaultCode::BusErrors => Some(0x8100),
            FaultCode::BusClosed => Some(0x8100),
            FaultCode::DcBusOverVoltage => Some(0x3210),
            FaultCode::DcBusUnderVoltage => Some(0x3220),
            FaultCode::OverCurrent => Some(0x2310),
            FaultCode::OverSpeed => Some(0x8400),
            FaultCode::SpeedTrackingError => Some(0x8400),
            FaultCode::FeedbackInvalid => Some(0x7300),
            FaultCode::DeadlineMisses => Some(0x6010),
            FaultCode::CommandWatchdog => Some(0x8100),
            FaultCode::ConfigInvalid => Some(0x6320),
            FaultCode::CanBusOff => Some(0x8140),
            FaultCode::TxOverrun => Some(0x8110),
            FaultCode::InterfaceDown => Some(0x8100),
            FaultCode::ConflictingFrames => Some(0x8100),
            FaultCode::DcBusImplausible => None,
            FaultCode::DriveReportedFault => Some(0x1000),
            FaultCode::DriveEnableMismatch => Some(0x8100),
            FaultCode::DriveRestarted => Some(0x8130),
        }
    }
}

/// A state-machine command from a client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveCommand {
    /// Start the drive (operation enabled).
    Enable,
    /// Turn the gates off.
    Disable,
    /// Ramp to zero at the quick-stop deceleration, then Disabled.
    QuickStop,
    /// Leave Fault for Disabled.
    ClearFaults,
}

/// Why a command was refused (nothing changed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Enable while a fault is latched.
    FaultLatched(FaultCode),
    /// Enable while a quick stop is running.
    QuickStopActive,
    /// Clear-faults while the cause of this fault is still present: the
    /// fault stays latched.
    FaultActive(FaultCode),
}

impl Refusal {
    /// The reason, for a client.
    pub fn reason(self) -> &'static str {
        match self {
            Refusal::FaultLatched(_) => "a fault is latched: clear faults first",
            Refusal::QuickStopActive => "a quick stop is running: wait for it to end",
            Refusal::FaultActive(_) => "the fault's cause is still present: remove it first",
        }
    }

    /// A number for the refusal (1: fault latched, 2: quick stop active,
    /// 3: fault still active).
    pub fn code(self) -> u16 {
        match self {
            Refusal::FaultLatched(_) => 1,
            Refusal::QuickStopActive => 2,
            Refusal::FaultActive(_) => 3,
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::FaultLatched(code) | Refusal::FaultActive(code) => {
                write!(f, "refused: {} ({})", self.reason(), code.name())
            }
            Refusal::QuickStopActive => write!(f, "refused: {}", self.reason()),
        }
    }
}

/// The state after `command` in `state`, or why it was refused.
/// `active`: the first fault whose cause is present now, if any: enable
/// is refused with it in any state, and so is clear-faults (a fault is
/// cleared only once no fault is active).
pub fn on_command(
    state: LoopState,
    command: DriveCommand,
    active: Option<FaultCode>,
) -> Result<LoopState, Refusal> {
    use LoopState::*;
    match (command, state, active) {
        (DriveCommand::Enable, Fault(code), _) => return Err(Refusal::FaultLatched(code)),
        (DriveCommand::Enable | DriveCommand::ClearFaults, _, Some(code)) => {
            return Err(Refusal::FaultActive(code))
        }
        _ => {}
    }
    match (command, state) {
        (DriveCommand::Enable, Disabled | Ready | Running) => Ok(Running),
        (DriveCommand::Enable, QuickStop) => Err(Refusal::QuickStopActive),
        (DriveCommand::Enable, Fault(code)) => Err(Refusal::FaultLatched(code)),
        (DriveCommand::Disable, Running | QuickStop) => Ok(Ready),
        (DriveCommand::Disable, Ready | Disabled) => Ok(Disabled),
        (DriveCommand::Disable, Fault(code)) => Ok(Fault(code)),
        (DriveCommand::QuickStop, Running) => Ok(QuickStop),
        (DriveCommand::QuickStop, s) => Ok(s),
        (DriveCommand::ClearFaults, Fault(_)) => Ok(Disabled),
        (DriveCommand::ClearFaults, s) => Ok(s),
    }
}

/// The state after a trip with `code`: Fault, unless a fault is latched
/// already (the first one is kept).
pub fn on_trip(state: LoopState, code: FaultCode) -> LoopState {
    match state {
        LoopState::Fault(first) => LoopState::Fault(first),
        _ => LoopState::Fault(code),
    }
}

/// The state once a quick stop has brought the motor to standstill.
pub fn on_quick_stop_done(state: LoopState) -> LoopState {
    match state {
        LoopState::QuickStop => LoopState::Disabled,
        s => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use LoopState::*;

    #[test]
    fn enable_runs_from_disabled_or_ready_and_is_refused_in_fault_or_quick_stop() {
        assert_eq!(
            on_command(Disabled, DriveCommand::Enable, None),
            Ok(Running)
        );
        assert_eq!(on_command(Ready, DriveCommand::Enable, None), Ok(Running));
        assert_eq!(on_command(Running, DriveCommand::Enable, None), Ok(Running));
        assert_eq!(
            on_command(QuickStop, DriveCommand::Enable, None),
            Err(Refusal::QuickStopActive)
        );
        let fault = Fault(FaultCode::LostFeedback);
        let refused = on_command(fault, DriveCommand::Enable, None).unwrap_err();
        assert_eq!(refused, Refusal::FaultLatched(FaultCode::LostFeedback));
        assert_eq!(
            refused.to_string(),
            "refused: a fault is latched: clear faults first (lost-feedback)"
        );
    }

    #[test]
    fn clear_faults_leads_to_disabled_never_to_running() {
        let fault = Fault(FaultCode::HeartbeatLost);
        assert_eq!(
            on_command(fault, DriveCommand::ClearFaults, None),
            Ok(Disabled)
        );
        for s in [Disabled, Ready, Running, QuickStop] {
            assert_eq!(on_command(s, DriveCommand::ClearFaults, None), Ok(s));
        }
    }

    #[test]
    fn a_fault_whose_cause_is_present_is_not_cleared_and_blocks_enable() {
        let fault = Fault(FaultCode::OverCurrent);
        let active = Some(FaultCode::DcBusUnderVoltage);
        let refused = on_command(fault, DriveCommand::ClearFaults, active).unwrap_err();
        assert_eq!(refused, Refusal::FaultActive(FaultCode::DcBusUnderVoltage));
        assert_eq!(refused.code(), 3);
        assert_eq!(
            refused.to_string(),
            "refused: the fault's cause is still present: remove it first (dc-bus-under-voltage)"
        );
        assert_eq!(
            on_command(Disabled, DriveCommand::Enable, active),
            Err(Refusal::FaultActive(FaultCode::DcBusUnderVoltage))
        );
        // In Fault, enable says the fault is latched first.
        assert_eq!(
            on_command(fault, DriveCommand::Enable, active),
            Err(Refusal::FaultLatched(FaultCode::OverCurrent))
        );
        // Disable and quick stop are never refused.
        assert_eq!(on_command(fault, DriveCommand::Disable, active), Ok(fault));
        assert_eq!(
            on_command(Running, DriveCommand::Disable, active),
            Ok(Ready)
        );
    }

    #[test]
    fn disable_and_quick_stop_turn_the_gates_off() {
        assert_eq!(on_command(Running, DriveCommand::Disable, None), Ok(Ready));
        assert_eq!(
            on_command(QuickStop, DriveCommand::Disable, None),
            Ok(Ready)
        );
        assert_eq!(on_command(Ready, DriveCommand::Disable, None), Ok(Disabled));
        let fault = Fault(FaultCode::BusErrors);
        assert_eq!(on_command(fault, DriveCommand::Disable, None), Ok(fault));
        assert_eq!(
            on_command(Running, DriveCommand::QuickStop, None),
            Ok(QuickStop)
        );
        assert_eq!(on_command(Ready, DriveCommand::QuickStop, None), Ok(Ready));
        assert_eq!(on_quick_stop_done(QuickStop), Disabled);
        assert_eq!(on_quick_stop_done(Running), Running);
        assert!(Running.gates_on() && QuickStop.gates_on());
        assert!(!Ready.gates_on() && !Disabled.gates_on() && !fault.gates_on());
    }

    #[test]
    fn a_trip_latches_the_first_fault() {
        let s = on_trip(Running, FaultCode::DriveWatchdog);
        assert_eq!(s, Fault(FaultCode::DriveWatchdog));
        assert_eq!(on_trip(s, FaultCode::BusClosed), s);
        assert_eq!(
            on_trip(Disabled, FaultCode::BusClosed).fault(),
            Some(FaultCode::BusClosed)
        );
    }

    #[test]
    fn statuswords_names_and_codes() {
        let words: Vec<_> = [
            Disabled,
            Ready,
            Running,
            QuickStop,
            Fault(FaultCode::BusClosed),
        ]
        .iter()
        .map(|s| (s.name(), s.statusword()))
        .collect();
        assert_eq!(
            words,
            [
                ("disabled", 0x0040),
                ("ready", 0x0021),
                ("running", 0x0027),
                ("quick-stop", 0x0007),
                ("fault", 0x0008)
            ]
        );
        for c in FaultCode::ALL {
            assert_eq!(FaultCode::from_code(c.code()), Some(c));
            assert_eq!(c.bit(), 1 << (c.code() - 1));
        }
        // 17 is the error-passive warning's number, not a fault.
        assert_eq!(FaultCode::from_code(17), None);
        assert_eq!(FaultCode::from_code(0), None);
        assert_eq!(
            Fault(FaultCode::LostFeedback).to_string(),
            "fault (lost-feedback)"
        );
    }
}
