//! The loop's side of the wire: sending frames, handling what arrives,
//! waiting for the due Feedback, and the start and end handshakes.

use crate::config::RtMode;
use crate::error::RtError;
use crate::frame_check::{FeedbackVerdict, StatusVerdict};
use crate::loop_core::{Core, Due};
use crate::state::{FaultCode, LoopState};
use crate::stats::StopReason;
use pmsm_bus::{BusCondition, BusError, BusEvents, CanBus};
use pmsm_protocol::{
    Command, DriveStatus, FaultFlags, Feedback, Frame, Heartbeat, LoadCommand, NodeId, NodeState,
};
use std::time::{Duration, Instant};

/// A heartbeat of the drive, as the loop read it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DriveHeartbeat {
    pub(crate) heartbeat: Heartbeat,
    /// Its boot-up on start (counter 0), or a counter lower than the last
    /// one: the drive started again.
    pub(crate) restarted: bool,
}

/// Whether a drive's heartbeat counter went from `before` to `now`
/// backwards, as a restarted drive's does. The counter wraps from 65535 to
/// 1 (0 is the boot-up's alone): a step from the top 256 values to the
/// bottom 256 is that wrap, seen across at most 255 lost heartbeats (25 s
/// at one per 100 ms, far past `heartbeat-lost`), not a restart.
pub(crate) fn counter_went_back(before: u16, now: u16) -> bool {
    let wrapped = before >= 0xFF00 && now <= 0x00FF;
    now < before && !wrapped
}

/// When a wait for a Feedback gives up.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Deadline {
    /// At this time on the loop's clock, ns.
    At(u64),
    /// This long (ns) after the wait first finds nothing queued: for a
    /// lockstep Command on a bus that answers inside `send`, where nothing
    /// arrives later than the send, so no clock is read while answers are
    /// queued.
    AfterNothingQueued(u64),
}

impl Deadline {
    /// `timeout_ns` after `from_ns`, or after nothing is found queued if
    /// no time was taken.
    pub(crate) fn after(from_ns: Option<u64>, timeout_ns: u64) -> Deadline {
        from_ns.map_or(Deadline::AfterNothingQueued(timeout_ns), |t| {
            Deadline::At(t + timeout_ns)
        })
    }
}

/// What waiting for the due Feedback gave.
pub(crate) enum Wait {
    Feedback(Feedback),
    Lost,
    Closed,
}

impl<B: CanBus> Core<'_, B> {
    pub(crate) fn send(&mut self, frame: Frame, node: NodeId) {
        match self.bus.send(&frame.encode(node)) {
            Ok(()) => {}
            Err(BusError::Closed) => self.on_bus_closed(),
            Err(e) => {
                self.stats.send_failures += 1;
                self.health.bus_error = true;
                self.classify(&e);
            }
        }
    }

    /// The bus was closed: the loop ends (`end_on_bus_closed`) or stays
    /// up in `Fault(BusClosed)`.
    pub(crate) fn on_bus_closed(&mut self) {
        if self.config.end_on_bus_closed {
            self.stop = Some(StopReason::BusClosed);
        } else {
            self.bus_closed = true;
        }
    }

    /// Notes the class of a bus error for the supervisor: a full transmit
    /// queue (ENOBUFS), the interface down (ENETDOWN).
    fn classify(&mut self, e: &BusError) {
        match e {
            BusError::TxOverrun | BusError::QueueFull => self.health.tx_full = true,
            BusError::InterfaceDown { .. } => self.health.interface_down = true,
            _ => {}
        }
    }

    /// Once per period: the bus's events since the last period (error
    /// frames, overflows, the link) and its condition, for the supervisor.
    pub(crate) fn take_bus_events(&mut self) {
        let events = self.bus.take_events();
        let condition = self.bus.condition();
        if events.contains(BusEvents::TX_OVERRUN) {
            self.health.tx_full = true;
        }
        if events.contains(BusEvents::RX_QUEUE_OVERFLOW) {
            self.stats.rx_queue_overflows += 1;
        }
        self.health.interface_down =
            condition == BusCondition::InterfaceDown || events.contains(BusEvents::INTERFACE_DOWN);
        self.health.bus_off =
            condition == BusCondition::BusOff || events.contains(BusEvents::BUS_OFF);
        self.health.error_passive = condition == BusCondition::ErrorPassive;
    }

    pub(crate) fn send_heartbeat(&mut self, state: NodeState) {
        let hb = Heartbeat {
            state,
            counter: self.heartbeat_counter,
            run_id: self.run_id,
            faults: FaultFlags::NONE,
        };
        self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1);
        self.send(Frame::Heartbeat(hb), NodeId::CONTROLLER);
    }

    /// Sends the pending load command if it is due at period `k`.
    pub(crate) fn send_due_load(&mut self, k: u64) {
        let Some(load) = self.pending_load else {
            return;
        };
        if load.at_period.is_some_and(|at| k < at) {
            return;
        }
        self.pending_load = None;
        let cmd = LoadCommand::new(load.torque_nm, load.rise_time_ms, true, self.load_sequence)
            .at_instant(load.instant);
        self.load_sequence = self.load_sequence.wrapping_add(1);
        self.send(Frame::LoadCommand(cmd), self.node());
    }

    /// Handles any frame but the awaited Feedback; returns the drive's
    /// heartbeat if it was one.
    fn handle_other(&mut self, node: NodeId, frame: Frame) -> Option<DriveHeartbeat> {
        if node != self.node() {
            self.stats.ignored_frames += 1;
            return None;
        }
        match frame {
            Frame::DriveStatus(s) => self.on_drive_status(s),
            Frame::LoadFeedback(l) => self.load_measured_nm = l.torque_measured_nm(),
            Frame::Heartbeat(h) => {
                self.stats.drive_heartbeats += 1;
                self.health.last_heartbeat_period = self.period;
                // A node's first heartbeat, its boot-up on start, carries
                // counter 0 and no run; its counter never goes back
                // otherwise (docs/protocol.md, "Heartbeat"). A heartbeat
                // of another run is not this drive's run at all (counted
                // where a run id is awaited): its counter says nothing.
                let restarted = if h.run_id == 0 || h.run_id == self.run_id {
                    let went_back = self
                        .health
                        .drive_heartbeat_counter
                        .is_some_and(|before| counter_went_back(before, h.counter));
                    self.health.drive_heartbeat_counter = Some(h.counter);
                    (h.state == NodeState::BootUp && h.counter == 0) || went_back
                } else {
                    false
                };
                return Some(DriveHeartbeat {
                    heartbeat: h,
                    restarted,
                });
            }
            Frame::Feedback(fb) => {
                if self.unanswered_last != Some(fb.sequence) {
                    self.on_unawaited_feedback(&fb);
                }
            }
            Frame::Command(_) | Frame::LoadCommand(_) => self.stats.ignored_frames += 1,
        }
        None
    }

    /// The drive's status: its DC bus, and its faults. A new watchdog trip
    /// (its count went up) is a fault, except with `auto_reenable`, where
    /// the loop's own recovery answers the gap that caused it; a hardware
    /// fault flag is one whenever it is set.
    fn on_drive_status(&mut self, s: DriveStatus) {
        match self.guard.status(&s, self.period) {
            StatusVerdict::Accepted => {}
            StatusVerdict::Stale => {
                self.stats.stale_drive_status += 1;
                return;
            }
            StatusVerdict::Implausible => {
                self.stats.implausible_drive_status += 1;
                self.flag(FaultCode::DcBusImplausible);
                return;
            }
        }
        // While the fault reset of a clear is still going out, a status
        // the drive sent before it took the reset says nothing new.
        self.health.drive_hardware = self.fault_reset_periods == 0
            && (s.faults.contains(FaultFlags::OVER_CURRENT)
                || s.faults.contains(FaultFlags::DC_BUS)
                || s.faults.contains(FaultFlags::OVER_SPEED));
        self.dc_bus_v = s.dc_bus_v();
        self.stats.last_drive_status = Some(s);
        let trips = s.watchdog_trips;
        if let Some(before) = self.health.drive_watchdog_trips {
            let new = trips.wrapping_sub(before);
            if new > 0 {
                self.stats.drive_watchdog_trips += u64::from(new);
                if !self.config.auto_reenable {
                    self.health.pending_trip = Some(FaultCode::DriveWatchdog);
                }
            }
        }
        self.health.drive_watchdog_trips = Some(trips);
        if self.health.drive_hardware {
            self.health.pending_trip = Some(FaultCode::DriveHardware);
        }
    }

    /// The drive restarted under the running loop (CANopen: a boot-up
    /// tells the master the node lost its state): the loop announces
    /// itself again (its boot-up heartbeat opens the drive's run) and
    /// forgets what it knew of the drive's status. Unless it was disabled
    /// it trips (also on top of a fault it is in, which the restart most
    /// likely caused): nothing runs the motor again without a clear and
    /// an enable. A disabled loop just lets the drive join.
    fn on_drive_restart(&mut self) {
        self.stats.drive_restarts += 1;
        self.send_heartbeat(NodeState::BootUp);
        self.guard.drive_restarted();
        self.health.drive_watchdog_trips = None;
        if self.state != LoopState::Disabled {
            self.health.drive_restarted = true;
        }
    }

    /// A trip for the end of this period, unless one is pending already.
    fn flag(&mut self, code: FaultCode) {
        self.health.pending_trip.get_or_insert(code);
    }

    /// A Feedback that is not the one awaited: a second answer for a
    /// period already answered is a conflict (fault); otherwise a late
    /// answer to a period given up on, or one to no Command in flight.
    fn on_unawaited_feedback(&mut self, fb: &Feedback) {
        if self.guard.answered(fb.sequence) {
            self.stats.duplicate_feedback += 1;
            self.flag(FaultCode::ConflictingFrames);
        } else {
            self.stats.late_feedback += 1;
        }
    }

    /// Judges a Feedback with an awaited sequence; `true` if the loop may
    /// step on it. Its fault and enabled bits are honoured: a latched
    /// fault while the loop runs the drive, or an enabled state that
    /// contradicts the Command, is a fault (the sample is still real).
    fn accept_feedback(&mut self, fb: &Feedback) -> bool {
        let commanded_enable = match self.guard.feedback(fb) {
            FeedbackVerdict::Fresh { commanded_enable } => commanded_enable,
            FeedbackVerdict::Duplicate => {
                self.stats.duplicate_feedback += 1;
                self.flag(FaultCode::ConflictingFrames);
                return false;
            }
            FeedbackVerdict::NotSent => {
                self.stats.stale_feedback += 1;
                return false;
            }
            FeedbackVerdict::Inconsistent => {
                self.stats.inconsistent_feedback += 1;
                return false;
            }
        };
        // The drive clears a watchdog trip on a Command with enable = 1:
        // a latched fault in its answer to one is a fault it keeps.
        if fb.fault && commanded_enable && self.state.gates_on() {
            self.flag(FaultCode::DriveReportedFault);
        }
        if commanded_enable != fb.enabled {
            self.stats.feedback_enable_mismatches += 1;
            if !fb.fault {
                self.flag(FaultCode::DriveEnableMismatch);
            }
        }
        true
    }

    /// Waits for Feedback `sequence` until `deadline_ns`, handling every
    /// other frame on the way. A Feedback of `early_sequence` (two-sample
    /// schedule: the answer to the Command just sent) is kept for the next
    /// period, and ends the wait: the one awaited, older, cannot follow it.
    /// What is already queued is taken even past the deadline.
    pub(crate) fn wait_feedback(
        &mut self,
        sequence: u8,
        mut deadline: Deadline,
        sent_ns: Option<u64>,
        early_sequence: Option<u8>,
    ) -> Wait {
        loop {
            let raw = match self.receive_until(&mut deadline) {
                Ok(Some(raw)) => raw,
                Ok(None) => return Wait::Lost,
                Err(BusError::Closed) => return Wait::Closed,
                Err(e) => {
                    self.stats.bus_errors += 1;
                    self.health.bus_error = true;
                    self.classify(&e);
                    return Wait::Lost;
                }
            };
            match Frame::decode(&raw) {
                Ok((node, Frame::Feedback(fb))) if node == self.node() => {
                    let awaited = fb.sequence == sequence;
                    let early = Some(fb.sequence) == early_sequence;
                    if !awaited && !early {
                        self.on_unawaited_feedback(&fb);
                        continue;
                    }
                    if !self.accept_feedback(&fb) {
                        continue;
                    }
                    if awaited {
                        if let Some(sent_ns) = sent_ns {
                            let rtt = self.clock.now_ns().saturating_sub(sent_ns);
                            self.stats.round_trip.record(rtt);
                        }
                        return Wait::Feedback(fb);
                    }
                    self.early_feedback = Some(fb);
                    return Wait::Lost;
                }
                Ok((node, frame)) => {
                    if let Some(h) = self.handle_other(node, frame) {
                        // A drive's "stopped" of this run ends it whatever
                        // its counter says (a forged one may carry any):
                        // the run is void, and announcing ourselves again
                        // would open a new one on the drive.
                        if !self.on_drive_heartbeat_in_run(&h.heartbeat) && h.restarted {
                            self.on_drive_restart();
                        }
                    }
                }
                Err(e) => self.stats.count_bad_frame(&e),
            }
        }
    }

    /// Lockstep: a drive's "stopped" of this run while it runs means the
    /// drive has ended it (it answers only a "stopped" of the run's id,
    /// which this loop sends only after its last period): the loop ends
    /// with the period (`StopReason::DriveEndedRun`) instead of waiting
    /// out every period's Feedback timeout. `true` if it ended the run.
    fn on_drive_heartbeat_in_run(&mut self, h: &Heartbeat) -> bool {
        let ended = self.config.mode == RtMode::Lockstep
            && h.state == NodeState::Stopped
            && h.run_id == self.run_id;
        if ended {
            self.stop.get_or_insert(StopReason::DriveEndedRun);
        }
        ended
    }

    /// The next frame before `deadline_ns` (busy-polling if configured);
    /// past the deadline, only what is already queued.
    fn receive_until(
        &mut self,
        deadline: &mut Deadline,
    ) -> Result<Option<pmsm_bus::RawFrame>, BusError> {
        if self.bus.answers_inline() {
            // Its answers were queued inside the send: a queued frame is
            // taken whatever the time, so the clock is read only when
            // none is (a receive is no system call here).
            if let Some(raw) = self.bus.try_recv()? {
                return Ok(Some(raw));
            }
        }
        let deadline_ns = match *deadline {
            Deadline::At(ns) => ns,
            Deadline::AfterNothingQueued(timeout_ns) => {
                let ns = self.clock.now_ns() + timeout_ns;
                *deadline = Deadline::At(ns);
                ns
            }
        };
        if self.config.feedback_busy_poll {
            loop {
                match self.bus.try_recv() {
                    Ok(None) if self.clock.now_ns() < deadline_ns => core::hint::spin_loop(),
                    other => return other,
                }
            }
        }
        if self.clock.now_ns() >= deadline_ns {
            self.bus.try_recv()
        } else {
            self.bus.recv_deadline(self.clock.instant_at(deadline_ns))
        }
    }

    /// Two-sample schedule: the Feedback of `due`, from the early slot or
    /// the bus (until `deadline_ns`).
    pub(crate) fn take_due_feedback(
        &mut self,
        due: Due,
        deadline: Deadline,
        just_sent: u8,
    ) -> Wait {
        if let Some(fb) = self.early_feedback.take() {
            if fb.sequence == due.sequence {
                if let Some(sent_ns) = due.sent_ns {
                    let rtt = self.clock.now_ns().saturating_sub(sent_ns);
                    self.stats.round_trip.record(rtt);
                }
                return Wait::Feedback(fb);
            }
            self.stats.late_feedback += 1;
        }
        self.wait_feedback(due.sequence, deadline, due.sent_ns, Some(just_sent))
    }

    /// Waits for a drive heartbeat satisfying `accept` until `deadline`,
    /// resending ours every 100 ms. Outside the periodic body.
    fn wait_for_drive_heartbeat(
        &mut self,
        ours: NodeState,
        deadline: Instant,
        accept: impl Fn(&Heartbeat) -> bool,
    ) -> Result<bool, RtError> {
        let mut resend_at = Instant::now();
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            if now >= resend_at {
                self.send_heartbeat(ours);
                resend_at = now + Duration::from_millis(100);
            }
            match self.bus.recv_deadline(resend_at.min(deadline)) {
                Ok(Some(raw)) => match Frame::decode(&raw) {
                    Ok((node, frame)) => {
                        if let Some(DriveHeartbeat {
                            heartbeat: h,
                            restarted,
                        }) = self.handle_other(node, frame)
                        {
                            if accept(&h) {
                                return Ok(true);
                            }
                            // A drive that just started (its boot-up) missed
                            // our boot-up: announce again now and wait for
                            // its answer.
                            if restarted && ours == NodeState::BootUp {
                                resend_at = Instant::now();
                            }
                            let other_run =
                                matches!(h.state, NodeState::BootUp | NodeState::Stopped)
                                    && h.run_id != self.run_id;
                            if other_run {
                                self.stats.foreign_run_heartbeats += 1;
                            }
                        }
                    }
                    Err(e) => self.stats.count_bad_frame(&e),
                },
                Ok(None) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Boot-up handshake: our heartbeat (boot-up, with the run id) tells
    /// the drive a run begins; its heartbeat answers. Lockstep insists on
    /// the drive's boot-up answer echoing our run id (it resets the
    /// emulator's run: an answer to another run's boot-up is not ours),
    /// free-running takes any heartbeat of the drive.
    pub(crate) fn startup(&mut self) -> Result<(), RtError> {
        let lockstep = self.config.mode == RtMode::Lockstep;
        let deadline = Instant::now() + self.config.startup_timeout;
        let run_id = self.run_id;
        self.stats.run_id = run_id;
        let answered = self.wait_for_drive_heartbeat(NodeState::BootUp, deadline, |h| {
            !lockstep || (h.state == NodeState::BootUp && h.run_id == run_id)
        })?;
        if !answered {
            return Err(RtError::DriveNotResponding {
                node: self.node().get(),
                timeout_ms: self.config.startup_timeout.as_millis() as u64,
            });
        }
        Ok(())
    }

    /// End of run: in free-running one last disabled Command (the drive
    /// turns its gates off at once), then our heartbeat "stopped",
    /// acknowledged by the drive's "stopped" echoing our run id (one of
    /// another run id is counted and ignored). The wait grows with the
    /// run: `shutdown_timeout + periods * shutdown_timeout_per_period`.
    pub(crate) fn shutdown(&mut self) {
        if self.stop == Some(StopReason::BusClosed) || self.bus_closed {
            return;
        }
        if self.config.mode == RtMode::FreeRunning {
            let c = Command::safe(self.command_sequence);
            self.guard.sent(c.sequence, c.vector, c.enable);
            self.send(Frame::Command(c), self.node());
        }
        let wait = shutdown_wait(&self.config, self.stats.periods);
        self.stats.shutdown_wait = wait;
        // A wait too long for the clock is one without end.
        let now = Instant::now();
        let deadline = now
            .checked_add(wait)
            .unwrap_or_else(|| now + Duration::from_secs(u64::from(u32::MAX)));
        let run_id = self.run_id;
        self.stats.drive_acknowledged_stop = self
            .wait_for_drive_heartbeat(NodeState::Stopped, deadline, |h| {
                h.state == NodeState::Stopped && h.run_id == run_id
            })
            .unwrap_or(false);
    }
}

/// How long the loop waits for the drive's acknowledgement of a run of
/// `periods` periods: `shutdown_timeout + periods *
/// shutdown_timeout_per_period` (saturating).
pub fn shutdown_wait(config: &crate::RtConfig, periods: u64) -> Duration {
    let per_ns = config.shutdown_timeout_per_period.as_nanos();
    let grows_ns = per_ns.saturating_mul(u128::from(periods));
    let grows = Duration::from_nanos(u64::try_from(grows_ns).unwrap_or(u64::MAX));
    config.shutdown_timeout.saturating_add(grows)
}

/// A run id for a loop not given one: never 0, and unlike the last run's
/// of this process or of another one started at another instant (the
/// clock's nanoseconds, the process id and a per-process counter, mixed).
pub(crate) fn draw_run_id() -> u16 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static DRAWN: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut x = nanos
        ^ u64::from(std::process::id()).rotate_left(32)
        ^ DRAWN
            .fetch_add(1, Ordering::Relaxed)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // splitmix64's finaliser: every input bit moves every output bit.
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^= x >> 31;
    match x as u16 {
        0 => 1,
        id => id,
    }
}

#[cfg(test)]
mod run_id_tests {
    use super::*;

    #[test]
    fn a_counter_that_wraps_is_not_a_restart_and_one_that_goes_back_is() {
        assert!(!counter_went_back(41, 42));
        assert!(!counter_went_back(65_535, 1), "the wrap skips 0");
        assert!(
            !counter_went_back(65_400, 30),
            "a wrap across lost heartbeats"
        );
        assert!(
            counter_went_back(42, 1),
            "a restarted drive counts from 1 again"
        );
        assert!(counter_went_back(40_000, 3));
        assert!(!counter_went_back(7, 7));
    }

    #[test]
    fn the_acknowledgement_wait_grows_with_the_run() {
        let config = crate::RtConfig {
            shutdown_timeout: Duration::from_secs(2),
            shutdown_timeout_per_period: Duration::from_micros(100),
            ..crate::RtConfig::lockstep()
        };
        assert_eq!(shutdown_wait(&config, 0), Duration::from_secs(2));
        assert_eq!(
            shutdown_wait(&config, 12_001),
            Duration::from_micros(3_200_100)
        );
        let far = shutdown_wait(&config, u64::MAX);
        assert_eq!(far, Duration::from_secs(2) + Duration::from_nanos(u64::MAX));
        let flat = crate::RtConfig::lockstep();
        assert_eq!(shutdown_wait(&flat, u64::MAX), flat.shutdown_timeout);
    }

    #[test]
    fn drawn_run_ids_are_never_zero_and_differ() {
        let ids: Vec<u16> = (0..64).map(|_| draw_run_id()).collect();
        assert!(ids.iter().all(|&id| id != 0));
        let mut distinct = ids.clone();
        distinct.sort_unstable();
        distinct.dedup();
        // 64 draws from 65 535 values: a repeat or two at most by chance.
        assert!(distinct.len() >= 60, "{ids:?}");
    }
}
