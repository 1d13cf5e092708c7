//! The emulated drive served inline: a [`CanBus`] with two nodes, the
//! caller and a lockstep [`Emulator`], on the caller's own thread.
//!
//! A frame the caller sends that the drive's acceptance filters take is
//! handed to [`Emulator::handle_frame`] at once, inside `send`; the drive's
//! answers that the caller's filters take are queued for its next receive.
//! So a lockstep Command is answered before `send` returns, with the very
//! frames, codec and emulator code of a drive on its own thread
//! ([`Emulator::spawn`]), and no thread waits for another: a period costs
//! the caller's work plus the drive's, nothing for the hand-off.
//!
//! Only lockstep: a free-running drive advances with the wall clock and
//! needs its own thread to keep its watchdog and slow frames going between
//! Commands.
//!
//! The emulator is the bus's: when the bus is dropped (the loop that owned
//! it has ended) the present run is closed, the trace file (if any) written
//! and the drive's [`EmuReport`] left in its [`InlineDrive`]. A frame the
//! emulator cannot follow (its plant refused to advance, a trace write
//! failed) closes the bus: the error is the report's.
//!
//! Bit times are not counted: this bus has no bit rate and no wire, so
//! its `BusStats` count frames, and `bits_sent` / `bits_received` stay 0
//! (a bit count of each frame, its CRC-15 and stuffing, would cost about
//! a tenth of a lockstep period). The bit times of the loop's traffic at
//! a real bit rate are the bus budget's (`pmsm_protocol::BusBudget`).

use crate::config::EmuMode;
use crate::drive::{Emulator, Event};
use crate::error::EmuError;
use crate::run::EmuReport;
use pmsm_bus::{BusError, BusMedium, BusStats, CanBus, IdFilter, RawFrame};
use pmsm_protocol::any_accepts;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

/// Answers the caller's receive queue holds; beyond that an answer is
/// dropped and counted (`BusStats::rx_queue_full_drops`), as a full socket
/// buffer would. A lockstep Command gets a Feedback and at most one slow
/// frame, a boot-up two frames: a caller that receives every period never
/// comes near it.
pub const INLINE_QUEUE_CAPACITY: usize = 64;

/// What the bus leaves behind when it is dropped.
type Outcome = Arc<Mutex<Option<Result<EmuReport, EmuError>>>>;

/// The caller's node of a bus whose other node is an emulated drive served
/// inline. `Send`: move it to the thread that runs the loop.
pub struct InlineBus {
    /// `None` only while the bus is being dropped.
    emulator: Option<Emulator>,
    drive_filters: [IdFilter; 3],
    caller_filters: Box<[IdFilter]>,
    /// The drive's answers, oldest first; never grows past its reserve.
    answers: VecDeque<RawFrame>,
    stats: BusStats,
    /// Why the drive stopped answering; the bus is closed from then on.
    failure: Option<EmuError>,
    outcome: Outcome,
}

/// The drive of an [`InlineBus`], as the code that built it keeps it.
#[derive(Clone)]
pub struct InlineDrive {
    outcome: Outcome,
}

impl InlineBus {
    /// A bus on which `emulator` (lockstep) serves the frames its filters
    /// take; the caller receives those of the drive's answers that
    /// `caller_filters` accept (an empty slice accepts all). Setup only:
    /// this allocates.
    pub fn new(
        emulator: Emulator,
        caller_filters: &[IdFilter],
    ) -> Result<(InlineBus, InlineDrive), EmuError> {
        if emulator.config().mode != EmuMode::Lockstep {
            return Err(EmuError::Config(
                "a drive served inline runs lockstep only (free-running needs its own thread)",
            ));
        }
        let outcome: Outcome = Arc::new(Mutex::new(None));
        let bus = InlineBus {
            drive_filters: emulator.rx_filters(),
            emulator: Some(emulator),
            caller_filters: caller_filters.into(),
            answers: VecDeque::with_capacity(INLINE_QUEUE_CAPACITY),
            stats: BusStats::default(),
            failure: None,
            outcome: Arc::clone(&outcome),
        };
        Ok((bus, InlineDrive { outcome }))
    }

    /// The emulated drive (its counters, its plant).
    pub fn emulator(&self) -> Option<&Emulator> {
        self.emulator.as_ref()
    }

    /// Answers waiting for the caller.
    pub fn queued(&self) -> usize {
        self.answers.len()
    }

    /// Hands `frame` to the drive and queues its answers; a drive that
    /// cannot go on closes the bus.
    fn serve(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let Some(emulator) = self.emulator.as_mut() else {
            return Err(BusError::Closed);
        };
        let (answers, caller_filters, stats) =
            (&mut self.answers, &self.caller_filters, &mut self.stats);
        // The bus takes every answer; one the caller's queue has no room
        // for is lost on its side, as on the threaded in-process bus.
        let mut deliver = |f: &RawFrame| {
            if any_accepts(caller_filters, f.id) {
                if answers.len() < INLINE_QUEUE_CAPACITY {
                    answers.push_back(*f);
                } else {
                    stats.rx_queue_full_drops += 1;
                }
            }
            true
        };
        // Lockstep has no wall clock: the time stamp is unused.
        let handled = emulator
            .handle_frame(frame, 0, &mut deliver)
            .and_then(|event| {
                if event == Event::RunEnded {
                    // As a drive on its own thread: the trace is saved
                    // before the end of the run is acknowledged.
                    emulator.save_trace()?;
                    emulator.acknowledge_stop(&mut deliver);
                }
                Ok(())
            });
        handled.map_err(|e| {
            self.failure = Some(e);
            BusError::Closed
        })
    }

    fn closed(&self) -> bool {
        self.failure.is_some()
    }

    fn pop(&mut self) -> Option<RawFrame> {
        let frame = self.answers.pop_front()?;
        self.stats.frames_received += 1;
        Some(frame)
    }
}

impl CanBus for InlineBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        if frame.id > pmsm_protocol::raw::MAX_STANDARD_ID || frame.len > 8 {
            return Err(BusError::InvalidFrame {
                id: frame.id,
                len: frame.len,
            });
        }
        if self.closed() {
            return Err(BusError::Closed);
        }
        self.stats.frames_sent += 1;
        if any_accepts(&self.drive_filters, frame.id) {
            self.serve(frame)?;
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<RawFrame>, BusError> {
        match self.pop() {
            Some(frame) => Ok(Some(frame)),
            None if self.closed() => Err(BusError::Closed),
            None => Ok(None),
        }
    }

    /// Nothing arrives on this bus but the answers to what the caller
    /// sent, all queued before its `send` returned: with none queued, the
    /// wait runs to its deadline, as a wait for a silent drive does.
    fn recv_deadline(&mut self, deadline: Instant) -> Result<Option<RawFrame>, BusError> {
        if let Some(frame) = self.try_recv()? {
            return Ok(Some(frame));
        }
        std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
        Ok(None)
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    fn answers_inline(&self) -> bool {
        true
    }

    fn medium(&self) -> BusMedium {
        BusMedium::InProcess {
            modelled_bitrate_bps: None,
        }
    }
}

impl Drop for InlineBus {
    /// Closes the drive's present run, writes its trace and leaves its
    /// report (or the first error) to the [`InlineDrive`].
    fn drop(&mut self) {
        let Some(mut emulator) = self.emulator.take() else {
            return;
        };
        emulator.finish();
        let saved = emulator.save_trace();
        let result = match self.failure.take() {
            Some(e) => Err(e),
            None => saved.map(|()| EmuReport {
                stats: emulator.stats(),
                bus: self.stats,
                runs: emulator.into_runs(),
            }),
        };
        *lock(&self.outcome) = Some(result);
    }
}

impl InlineDrive {
    /// The drive's report, once its bus has been dropped (the loop that
    /// owned it has ended); `None` while the bus lives, or once taken.
    pub fn take_report(&self) -> Option<Result<EmuReport, EmuError>> {
        lock(&self.outcome).take()
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // Filled once, by a drop that cannot panic half-way: a poisoned lock
    // still holds a whole value.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::EmuConfig;
    use pmsm_core::VoltageVector;
    use pmsm_protocol::{Command, Frame, Heartbeat, NodeId, NodeState};
    use std::time::Duration;

    fn controller_filters(node: NodeId) -> [IdFilter; 4] {
        pmsm_protocol::controller_rx_filters(node)
    }

    fn heartbeat(state: NodeState, counter: u16) -> RawFrame {
        Frame::Heartbeat(Heartbeat {
            state,
            counter,
            run_id: 1,
            faults: pmsm_protocol::FaultFlags::NONE,
        })
        .encode(NodeId::CONTROLLER)
    }

    fn decode_all(bus: &mut InlineBus) -> Vec<Frame> {
        let mut frames = Vec::new();
        while let Some(raw) = bus.try_recv().unwrap() {
            frames.push(Frame::decode(&raw).unwrap().1);
        }
        frames
    }

    #[test]
    fn a_command_is_answered_before_send_returns() {
        let emu = Emulator::new(EmuConfig {
            trace_capacity: 8,
            ..EmuConfig::default()
        })
        .unwrap();
        let node = emu.config().node;
        let (mut bus, drive) = InlineBus::new(emu, &controller_filters(node)).unwrap();
        bus.send(&heartbeat(NodeState::BootUp, 0)).unwrap();
        let boot = decode_all(&mut bus);
        assert!(
            matches!(boot[..], [Frame::DriveStatus(_), Frame::Heartbeat(h)] if h.state == NodeState::BootUp)
        );
        let mut received = boot.len();
        for k in 0..3u8 {
            let c = Frame::Command(Command::new(VoltageVector::V2, true, k)).encode(node);
            bus.send(&c).unwrap();
            // The Feedback first, then any slow frame due in the period.
            let answers = decode_all(&mut bus);
            match answers.first() {
                Some(Frame::Feedback(fb)) => assert_eq!(fb.sequence, k),
                other => panic!("expected Feedback {k}, got {other:?}"),
            }
            received += answers.len();
        }
        // Nothing else can come: a receive waits to its deadline.
        let t0 = Instant::now();
        let none = bus.recv_deadline(t0 + Duration::from_millis(5)).unwrap();
        assert_eq!(none, None);
        assert!(t0.elapsed() >= Duration::from_millis(5));
        // "stopped": the run ends and is acknowledged at once.
        bus.send(&heartbeat(NodeState::Stopped, 1)).unwrap();
        assert!(
            matches!(decode_all(&mut bus)[..], [Frame::Heartbeat(h)] if h.state == NodeState::Stopped)
        );
        let stats = bus.stats();
        assert_eq!(stats.frames_sent, 5);
        assert_eq!(stats.frames_received, received as u64 + 1);
        // No wire, no bit times.
        assert_eq!((stats.bits_sent, stats.bits_received), (0, 0));
        assert!(drive.take_report().is_none(), "the bus still lives");
        drop(bus);
        let report = drive.take_report().unwrap().unwrap();
        assert_eq!(report.runs.len(), 1);
        assert_eq!(report.runs[0].points.len(), 3);
        assert_eq!(report.stats.commands, 3);
        assert_eq!(report.bus, stats);
        assert!(drive.take_report().is_none(), "taken once");
    }

    #[test]
    fn frames_outside_the_filters_are_carried_but_not_served() {
        let emu = Emulator::new(EmuConfig::default()).unwrap();
        let node = emu.config().node;
        // The caller takes nothing back.
        let (mut bus, _drive) = InlineBus::new(emu, &[IdFilter::ACCEPT_NONE]).unwrap();
        bus.send(&heartbeat(NodeState::BootUp, 0)).unwrap();
        assert_eq!(bus.try_recv().unwrap(), None);
        // A frame for another node: on the bus, not for this drive.
        let other = pmsm_protocol::NodeId::new(node.get() % 15 + 1).unwrap();
        let c = Frame::Command(Command::new(VoltageVector::V1, true, 0)).encode(other);
        bus.send(&c).unwrap();
        assert_eq!(bus.emulator().unwrap().stats().commands, 0);
        assert_eq!(bus.stats().frames_sent, 2);
        let bad = RawFrame {
            id: 0x800,
            len: 1,
            data: [0; 8],
        };
        assert!(matches!(bus.send(&bad), Err(BusError::InvalidFrame { .. })));
        assert_eq!(bus.stats().frames_sent, 2);
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let emu = Emulator::new(EmuConfig::default()).unwrap();
        let node = emu.config().node;
        let (mut bus, _drive) = InlineBus::new(emu, &controller_filters(node)).unwrap();
        bus.send(&heartbeat(NodeState::BootUp, 0)).unwrap();
        for k in 0..INLINE_QUEUE_CAPACITY {
            let c = Frame::Command(Command::new(VoltageVector::V0, true, k as u8)).encode(node);
            bus.send(&c).unwrap();
        }
        assert_eq!(bus.queued(), INLINE_QUEUE_CAPACITY);
        assert!(bus.stats().rx_queue_full_drops >= 2);
    }

    #[test]
    fn a_drive_that_cannot_go_on_closes_the_bus_with_its_error() {
        let dir = std::env::temp_dir().join(format!("pmsm-emu-inline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let emu = Emulator::new(EmuConfig {
            trace_capacity: 8,
            trace_path: Some(dir.join("trace.csv")),
            ..EmuConfig::default()
        })
        .unwrap();
        let node = emu.config().node;
        let (mut bus, drive) = InlineBus::new(emu, &controller_filters(node)).unwrap();
        bus.send(&heartbeat(NodeState::BootUp, 0)).unwrap();
        let c = Frame::Command(Command::new(VoltageVector::V1, true, 0)).encode(node);
        bus.send(&c).unwrap();
        // The trace can no longer be written when the run ends.
        std::fs::remove_dir_all(&dir).unwrap();
        let stopped = heartbeat(NodeState::Stopped, 1);
        assert!(matches!(bus.send(&stopped), Err(BusError::Closed)));
        // What was queued before is still delivered, then: closed.
        assert!(bus.try_recv().unwrap().is_some());
        while let Ok(Some(_)) = bus.try_recv() {}
        assert!(matches!(bus.try_recv(), Err(BusError::Closed)));
        assert!(matches!(bus.send(&c), Err(BusError::Closed)));
        drop(bus);
        let report = drive.take_report().unwrap();
        assert!(matches!(report, Err(EmuError::Trace { .. })), "{report:?}");
    }

    #[test]
    fn a_free_running_drive_is_refused() {
        let emu = Emulator::new(EmuConfig {
            mode: EmuMode::FreeRunning,
            ..EmuConfig::default()
        })
        .unwrap();
        assert!(matches!(InlineBus::new(emu, &[]), Err(EmuError::Config(_))));
    }
}
