//! Why the daemon did not start, or stopped badly.

use std::path::PathBuf;

/// A daemon error; its message is one line for the log or the terminal.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The configuration cannot run (exit code 2).
    #[error("{0}")]
    Config(String),
    /// The drive could not be opened or did not answer.
    #[error("drive: {0}")]
    Drive(String),
    /// The real-time loop failed.
    #[error("real-time loop: {0}")]
    Loop(#[from] pmsm_rt::RtError),
    /// Another daemon answers on the socket path.
    #[error("another pmsmd is already listening on {0} (stop it, or pass --socket PATH)")]
    AlreadyRunning(PathBuf),
    /// The socket could not be made.
    #[error("control socket {path}: {source}")]
    Socket {
        /// Its path.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The async runtime or a thread could not start.
    #[error("{what}: {source}")]
    Runtime {
        /// What was being started.
        what: &'static str,
        /// Why it failed.
        source: std::io::Error,
    },
}

impl DaemonError {
    /// The process exit code for it: 2 for configuration, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            DaemonError::Config(_) => 2,
            _ => 1,
        }
    }
}

impl From<crate::config::ConfigError> for DaemonError {
    fn from(e: crate::config::ConfigError) -> Self {
        DaemonError::Config(e.0)
    }
}
