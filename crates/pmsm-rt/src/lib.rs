//! pmsm-rt: the real-time control loop of pmsm-hil.
//!
//! One dedicated thread (SCHED_FIFO, optional CPU affinity, `mlockall`) runs
//! one [`pmsm_control::DriveController`] sample per period against a drive on
//! a [`pmsm_bus::CanBus`]. The loop is the clock master (see
//! `docs/protocol.md`): at each absolute deadline `t_k` it sends Command k
//! (the period's SYNC), waits for Feedback k until a deadline, computes the
//! vector for Command k+1 and publishes telemetry. With the controller's
//! `ActuationDelay::TwoSample` it steps on Feedback k-1 instead (a
//! one-cycle pipeline for round trips that do not fit in a period). It talks to the rest of
//! the process only through bounded crossbeam channels.
//!
//! What the loop body may do (checked by `tests/no_alloc.rs`): CAN
//! read/write and poll, the timer, `try_recv`/`try_send` on its channels,
//! arithmetic. No allocation, no lock, no log call. See `docs/realtime.md`.

mod clock;
mod command;
mod config;
mod core;
mod error;
mod histogram;
mod period;
pub mod policy;
mod run;
mod sched;
mod stats;
mod telemetry;
mod wire;

pub use clock::MonoClock;
pub use command::{CommandError, RtCommand, RtCommander, MAX_COMMANDS_PER_PERIOD};
pub use config::{RtConfig, RtMode};
pub use error::RtError;
pub use histogram::{LatencyHistogram, Percentiles};
pub use policy::MAX_SAFE_COAST_PERIODS;
pub use run::{controller_filters, RtHandle, RtLoop};
pub use sched::{RealtimeOutcome, RealtimeSetup};
pub use stats::{LoopStats, StopReason};
pub use telemetry::{LoopState, Telemetry};
