//! pmsm-rt: the real-time control loop of pmsm-hil.
//!
//! One dedicated thread (SCHED_FIFO, optional CPU affinity, `mlockall`) runs
//! one [`pmsm_control::DriveController`] sample per period against a drive on
//! a [`pmsm_bus::CanBus`]. The loop is the clock master (see
//! `docs/protocol.md`): at each absolute deadline `t_k` it sends Command k
//! (the period's SYNC), waits for Feedback k until a deadline, computes the
//! vector for Command k+1 and publishes telemetry. With the controller's
//! `ActuationDelay::TwoSample` it steps on Feedback k-1 instead (a one-cycle
//! pipeline for round trips that do not fit in a period). It talks to the
//! rest of the process only through bounded wait-free rings (`rtrb`, see
//! [`ring`]): commands in, telemetry and acks out; the loop never waits
//! on a reader or a commander.
//!
//! What the controller does when a Feedback is lost or periods are missed
//! is decided in one place, the pure [`policy`] module; the drive's states
//! (the CiA 402 subset [`LoopState`]: Disabled, Ready, Running, QuickStop,
//! Fault with a [`FaultCode`], docs/faults.md) are a pure state machine
//! beside it.
//!
//! # The API a service uses
//!
//! A daemon runs the loop on its real-time thread and talks to it only
//! through these, none of which blocks the loop:
//! - [`RtCommander::send`] with a [`CommandId`] and a [`Request`] (set-point
//!   with an optional ramp, load, enable, disable, quick stop, clear
//!   faults, a bumpless controller switch, stop), checked at the boundary;
//! - the [`Ack`] channel ([`RtLoop::acks`]): each command with an id is
//!   reported applied or refused with a [`Refusal`] and its reason;
//! - the [`Telemetry`] channel ([`RtLoop::telemetry`]);
//! - the [`StatusReader`] ([`RtLoop::status_reader`]): a [`LoopStatus`]
//!   snapshot (counters, state and fault, last applied id, latency
//!   percentiles, lag, bus counters) published without a lock, and
//!   [`StatusReader::periods_done`], the heartbeat a watchdog checks;
//! - the [`FlightReader`] ([`RtLoop::flight_recorder`]): the last
//!   `RtConfig::flight_recorder_periods` periods at full rate, copied out
//!   while the loop writes (torn or overwritten samples are counted, never
//!   returned; docs/flight-recorder.md);
//! - [`RtConfig::pace`] for a simulation paced at a multiple of real time.
//!
//! What the loop body may do (checked by `tests/no_alloc.rs`): CAN
//! read/write and poll, the timer, `try_recv`/`try_send` on its channels,
//! arithmetic. No allocation, no lock, no log call. See `docs/realtime.md`.
//!
//! # Example
//!
//! The loop in lockstep against the emulated drive on the in-process bus
//! (a SocketCAN bus opened with [`controller_filters`] runs the same way,
//! free-running with `RtConfig::default()`):
//!
//! ```
//! use pmsm_bus::{InProcessBus, InProcessConfig};
//! use pmsm_control::{DriveConfig, DriveController, FtcFtdo, FtcFtdoConfig};
//! use pmsm_emu::{EmuConfig, EmuLimits, EmuMode, Emulator};
//! use pmsm_rt::{controller_filters, LoopState, Outcome, Request, RtConfig, RtLoop};
//! use std::time::Duration;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let rt = RtConfig {
//!     max_periods: Some(2_000), // 0.1 s, then the loop stops by itself
//!     ..RtConfig::lockstep()
//! };
//! let bus = InProcessBus::new(InProcessConfig::default());
//! let emulator = Emulator::new(EmuConfig {
//!     node: rt.node,
//!     mode: EmuMode::Lockstep,
//!     ..EmuConfig::default()
//! })?;
//! let drive_endpoint = bus.endpoint(&emulator.rx_filters());
//! let drive = emulator.spawn(drive_endpoint, EmuLimits::default())?;
//!
//! let cfg = DriveConfig::default();
//! let speed = FtcFtdo::new(FtcFtdoConfig::default(), &cfg.motor)?;
//! let controller = DriveController::new(cfg, speed.into())?;
//! let rt_loop = RtLoop::new(rt, bus.endpoint(&controller_filters(rt.node)), controller)?;
//! let commander = rt_loop.commander(); // checked commands, usable before start
//! commander.set_speed(1000.0)?; // refused outside +-max_speed_rpm
//! commander.enable()?;
//! let handle = rt_loop.start()?; // logs the bus budget, spawns "pmsm-rt"
//! // A command with an id is acknowledged in the period that takes it.
//! handle.commander().send(7, Request::SetSpeed { speed_rpm: 500.0, ramp_rpm_s: Some(10_000.0) })?;
//! let ack = handle.acks().recv_timeout(Duration::from_secs(10))?;
//! assert_eq!((ack.id, ack.outcome), (7, Outcome::Applied));
//! let status = handle.status_reader().clone(); // for any thread
//! let stats = handle.join()?;
//! assert_eq!(stats.periods, 2_000);
//! assert_eq!(stats.lost_feedback, 0);
//! assert_eq!(status.status().state, LoopState::Running);
//! assert_eq!(status.status().last_applied_id, 7);
//! drive.finish()?;
//! # Ok(())
//! # }
//! ```

#![deny(missing_docs)]

mod cadence;
mod clock;
mod command;
mod config;
mod error;
mod flight;
mod frame_check;
mod histogram;
mod loop_core;
mod period;
pub mod policy;
pub mod ring;
mod run;
mod sched;
mod standstill;
mod state;
mod stats;
mod status;
mod supervisor;
mod telemetry;
mod wire;

pub use clock::MonoClock;
pub use command::{
    Ack, CommandError, CommandId, LoadInstant, Outcome, Request, RtCommander,
    MAX_COMMANDS_PER_PERIOD,
};
pub use config::{RtConfig, RtMode};
pub use error::RtError;
pub use flight::{
    CopyReport, FlightReader, FlightSample, WindowTooLong, FLIGHT_SLOT_BYTES,
    MAX_FLIGHT_RECORDER_PERIODS,
};
pub use histogram::{LatencyHistogram, Percentiles};
pub use policy::MAX_SAFE_COAST_PERIODS;
pub use ring::{RecvTimeoutError, RingReceiver, TryRecvError};
pub use run::{controller_filters, AckReceiver, RtHandle, RtLoop};
pub use sched::{RealtimeOutcome, RealtimeSetup};
pub use state::{DriveCommand, FaultCode, LoopState, Refusal};
pub use stats::{LoopStats, StopReason};
pub use status::{BusCounters, FrameCounters, LoopStatus, StatusReader};
pub use supervisor::{
    FaultLimits, FaultRecord, FaultSet, FaultSnapshot, Findings, FirstFault, OutputSignals,
    Signals, Supervisor, Warning, Warnings,
};
pub use telemetry::{Telemetry, TelemetryChannel, TelemetryReceiver};
pub use wire::shutdown_wait;
