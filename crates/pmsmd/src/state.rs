//! The drive's state machine is the loop's (`pmsm_rt`): the subset of CiA
//! 402 that fits (Disabled = switch on disabled, Ready, Running =
//! operation enabled, QuickStop, Fault with a numbered code), with the
//! equivalent statusword (0x6041) and the fault codes of `docs/faults.md`.
//! The daemon reports it as the loop publishes it.

pub use pmsm_rt::{FaultCode, LoopState as DriveState, Refusal};

/// The latched fault's code, 0 if none.
pub fn fault_code(state: DriveState) -> u16 {
    state.fault().map_or(0, FaultCode::code)
}
