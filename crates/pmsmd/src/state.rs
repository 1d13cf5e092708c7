//! The drive's state as the daemon reports it: the subset of CiA 402 that
//! fits (Disabled = switch on disabled, Ready, Running = operation enabled,
//! QuickStop, Fault), with the equivalent statusword (0x6041) and the
//! numbered fault codes of `docs/faults.md`.

use pmsm_rt::LoopState;

/// A latched fault, by code (`docs/faults.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
pub enum FaultCode {
    /// Too many consecutive Feedbacks lost: the loop put the drive in its
    /// safe state.
    LostFeedback = 1,
}

impl FaultCode {
    /// Its number.
    pub fn code(self) -> u16 {
        self as u16
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            FaultCode::LostFeedback => "lost-feedback",
        }
    }

    /// The CiA 402 error code (0x603F) it maps to.
    pub fn cia402_error_code(self) -> Option<u16> {
        match self {
            // 0x8100: communication (CAN) error.
            FaultCode::LostFeedback => Some(0x8100),
        }
    }
}

/// The drive state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DriveState {
    /// Switch on disabled: gates off.
    #[default]
    Disabled,
    /// Ready to switch on: the loop runs, gates off, no fault.
    Ready,
    /// Operation enabled: following the speed reference.
    Running,
    /// Ramping to zero at the quick-stop deceleration, then Disabled.
    QuickStop,
    /// A fault is latched; `clear-faults` leaves it for Disabled.
    Fault(FaultCode),
}

impl DriveState {
    /// The state of today's loop record.
    pub fn from_loop(s: LoopState) -> DriveState {
        match s {
            LoopState::Disabled => DriveState::Disabled,
            LoopState::Running => DriveState::Running,
            LoopState::SafeStateLostFeedback => DriveState::Fault(FaultCode::LostFeedback),
        }
    }

    /// Name in status and telemetry.
    pub fn name(self) -> &'static str {
        match self {
            DriveState::Disabled => "disabled",
            DriveState::Ready => "ready",
            DriveState::Running => "running",
            DriveState::QuickStop => "quick-stop",
            DriveState::Fault(_) => "fault",
        }
    }

    /// The CiA 402 statusword (0x6041) of the state: bits 0 ready to
    /// switch on, 1 switched on, 2 operation enabled, 3 fault, 5 quick stop
    /// (0 = active), 6 switch on disabled.
    pub fn statusword(self) -> u16 {
        match self {
            DriveState::Disabled => 0x0040,
            DriveState::Ready => 0x0021,
            DriveState::Running => 0x0027,
            DriveState::QuickStop => 0x0007,
            DriveState::Fault(_) => 0x0008,
        }
    }

    /// The latched fault's code, 0 if none.
    pub fn fault_code(self) -> u16 {
        match self {
            DriveState::Fault(f) => f.code(),
            _ => 0,
        }
    }
}
