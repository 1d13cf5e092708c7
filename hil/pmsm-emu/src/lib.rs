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
//! Use it in process, on its own thread ([`Emulator::spawn`] on an
//! in-process bus endpoint) or served inline on the caller's thread
//! ([`InlineBus`], lockstep: no thread hand-off per period), or through
//! the `pmsm-emu` binary on a SocketCAN interface.
//! The per-frame path allocates nothing (the trace is reserved per run).
//!
//! Frame by frame, without a bus: a lockstep drive answers each Command
//! with the Feedback of the same sequence.
//!
//! ```
//! use pmsm_core::VoltageVector;
//! use pmsm_emu::{EmuConfig, Emulator, Event};
//! use pmsm_protocol::{Command, FaultFlags, Frame, Heartbeat, NodeId, NodeState, RawFrame};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut drive = Emulator::new(EmuConfig {
//!     trace_capacity: 16,
//!     ..EmuConfig::default()
//! })?;
//! let node = drive.config().node;
//! let mut sent: Vec<RawFrame> = Vec::new();
//! let boot = Heartbeat { state: NodeState::BootUp, counter: 0, run_id: 7, faults: FaultFlags::NONE };
//! let boot = Frame::Heartbeat(boot).encode(NodeId::CONTROLLER);
//! drive.handle_frame(&boot, 0, &mut |f| { sent.push(*f); true })?;
//! for k in 0..3u8 {
//!     let command = Frame::Command(Command::new(VoltageVector::V2, true, k)).encode(node);
//!     let event = drive.handle_frame(&command, 0, &mut |f| { sent.push(*f); true })?;
//!     assert_eq!(event, Event::None);
//! }
//! let feedbacks: Vec<u8> = sent
//!     .iter()
//!     .filter_map(|f| match Frame::decode(f) {
//!         Ok((_, Frame::Feedback(fb))) => Some(fb.sequence),
//!         _ => None,
//!     })
//!     .collect();
//! assert_eq!(feedbacks, [0, 1, 2]);
//!
//! let stopped = Heartbeat { state: NodeState::Stopped, counter: 1, run_id: 7, faults: FaultFlags::NONE };
//! let stopped = Frame::Heartbeat(stopped).encode(NodeId::CONTROLLER);
//! let ended = drive.handle_frame(&stopped, 0, &mut |_| true)?;
//! assert_eq!(ended, Event::RunEnded);
//! assert_eq!(drive.runs()[0].points.len(), 3);
//! assert_eq!(drive.runs()[0].run_id, 7);
//! # Ok(())
//! # }
//! ```

#![deny(missing_docs)]

mod config;
mod drive;
mod error;
mod inline;
mod run;
mod sink;
pub mod trace;

pub use config::{EmuConfig, EmuMode, DEFAULT_WATCHDOG_PERIODS, MAX_TRACE_CAPACITY};
pub use drive::{
    DcBusInjection, FaultInjection, ProtectionConfig, SafeReaction, DC_BUS_SLEW_V_PER_PERIOD,
};
pub use drive::{
    EmuStats, Emulator, Event, SendFrame, VECTOR_LIFETIME_PERIODS, ZERO_VECTOR_GRACE_PERIODS,
};
pub use error::EmuError;
pub use inline::{InlineBus, InlineDrive, INLINE_QUEUE_CAPACITY};
pub use run::{EmuHandle, EmuLimits, EmuReport};
pub use sink::{FileTraceSink, TraceSink};
pub use trace::{EmuRun, TruePoint};
