//! pmsmd: the pmsm-hil service.
//!
//! The 20 kHz loop of `pmsm-rt` runs on its real-time thread against the
//! drive ([`drive`]: the embedded emulator in lockstep, or SocketCAN);
//! a plain thread moves its telemetry into tokio ([`telemetry`]); a tokio
//! runtime on other threads serves the control socket ([`server`], one
//! file per request under `cmd/`) whose wire contract is `pmsm-api`.
//!
//! ```no_run
//! let mut config = pmsmd::Config::default();
//! config.socket.path = Some("/tmp/pmsmd-example.sock".into());
//! let daemon = pmsmd::Daemon::start(config)?;
//! let mut client = pmsm_api::Client::connect(daemon.socket_path(), None)?;
//! println!("{}", client.status()?.state);
//! daemon.shutdown()?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Reference: `docs/service.md` (running it) and `docs/control-socket.md`
//! (the protocol).
#![deny(missing_docs)]

pub mod affinity;
pub mod cli;
mod cmd;
pub mod config;
mod connection;
mod daemon;
pub mod drive;
mod error;
mod flight;
mod line;
pub mod notify;
mod recorder;
mod rt_thread;
mod sample;
mod server;
mod shared;
mod shutdown;
pub mod state;
mod telemetry;
mod window;

pub use cli::Cli;
pub use config::{Config, ConfigError, DriveMode, InjectSpec, Pace};
pub use daemon::{Daemon, DaemonHandle};
pub use error::DaemonError;
