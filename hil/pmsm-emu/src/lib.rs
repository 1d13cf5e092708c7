//! pmsm-emu: the emulated drive and motor stand of pmsm-hil.
//!
//! An [`Emulator`] runs the plant of `pmsm-plant` behind the CAN protocol
//! of `pmsm-protocol` for one node: it answers every Command with a
//! Feedback sampled after advancing the model (free-running by the wall
//! clock, or lockstep by exactly one period), takes load commands for the
//! stand, sends DriveStatus, LoadFeedback and Heartbeat at their slow
//! rates, keeps a watchdog that puts the gates off (pulse inhibit, not the
//! short circuit V0), counts and ignores malformed
//! frames, and records the true state (which only it knows) per run.
//!
//! Use it in process ([`Emulator::spawn`] on an in-process bus endpoint)
//! or through the `pmsm-emu` binary on a SocketCAN interface.
//! The per-frame path allocates nothing (the trace is reserved per run).

mod config;
mod drive;
mod error;
mod run;
pub mod trace;

pub use config::{EmuConfig, EmuMode, DEFAULT_WATCHDOG_PERIODS};
pub use drive::{EmuStats, Emulator, Event, VECTOR_LIFETIME_PERIODS, ZERO_VECTOR_GRACE_PERIODS};
pub use error::EmuError;
pub use run::{EmuHandle, EmuLimits, EmuReport};
pub use trace::{EmuRun, TruePoint};
