//! Why a request was refused.

use serde::{Deserialize, Serialize};

/// A machine-readable reason for a refusal; the reply also carries a
/// sentence for people.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The line is not valid UTF-8 or not JSON.
    Malformed,
    /// Valid JSON, but not a known request, or a field is missing or of the
    /// wrong type.
    InvalidRequest,
    /// A number is NaN, infinite or outside its limit (nothing is clamped).
    OutOfRange,
    /// The line is longer than [`crate::MAX_LINE_BYTES`].
    LineTooLong,
    /// The drive's state does not allow it now (for example enable while a
    /// fault is latched).
    Refused,
    /// The real-time loop did not take the command (its queue is full, or
    /// it has ended).
    LoopUnavailable,
    /// A file could not be opened or written.
    Io,
    /// The daemon is shutting down.
    ShuttingDown,
}

/// A request the daemon refuses, with its code and reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{reason}")]
pub struct RequestError {
    /// What kind of refusal.
    pub code: ErrorCode,
    /// One sentence for people.
    pub reason: String,
}

impl RequestError {
    /// A refusal with `code` and `reason`.
    pub fn new(code: ErrorCode, reason: impl Into<String>) -> RequestError {
        RequestError {
            code,
            reason: reason.into(),
        }
    }
}
