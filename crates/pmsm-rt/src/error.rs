//! Errors of the real-time loop.

use pmsm_bus::BusError;

/// Why the loop did not start or stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// A configuration value out of range; nothing was started.
    #[error("invalid real-time configuration: {0}")]
    Config(&'static str),
    /// `require_realtime` was set and the kernel refused what it asked.
    #[error("real-time setup refused ({what}): {reason}")]
    RealtimeRefused {
        /// What was refused (SCHED_FIFO, affinity, mlockall).
        what: &'static str,
        /// The kernel's answer.
        reason: String,
    },
    /// The loop thread could not be spawned.
    #[error("cannot spawn the loop thread: {0}")]
    Spawn(std::io::Error),
    /// The drive did not answer the start-up heartbeat in time.
    #[error(
        "drive {node} did not answer the controller's boot-up heartbeat within {timeout_ms} ms"
    )]
    DriveNotResponding {
        /// The drive's node id.
        node: u8,
        /// How long the loop waited, ms.
        timeout_ms: u64,
    },
    /// The bus failed.
    #[error("bus error: {0}")]
    Bus(#[from] BusError),
    /// The loop thread panicked (a bug).
    #[error("the loop thread panicked")]
    Panicked,
}

impl RtError {
    /// The fault code of the error, where it is one (docs/faults.md): a
    /// configuration refused is `config-invalid` (code 15), the loop does
    /// not start.
    pub fn fault_code(&self) -> Option<crate::FaultCode> {
        match self {
            RtError::Config(_) => Some(crate::FaultCode::ConfigInvalid),
            _ => None,
        }
    }
}
