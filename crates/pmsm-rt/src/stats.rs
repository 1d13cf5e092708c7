//! What the loop counted; returned by `RtHandle::join`.

use crate::histogram::{LatencyHistogram, Percentiles};
use crate::policy::{Action, Decision};
use crate::sched::RealtimeSetup;
use crate::status::FrameCounters;
use pmsm_bus::BusStats;
use pmsm_protocol::{DecodeError, DriveStatus};
use std::time::Duration;

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StopReason {
    /// A `Stop` command.
    #[default]
    StopCommand,
    /// `max_periods` Commands were sent.
    PeriodLimit,
    /// Every `RtCommander` was dropped: nobody can stop it any more.
    CommandChannelClosed,
    /// The bus was closed under the loop.
    BusClosed,
    /// Lockstep: the drive said "stopped" for this loop's run id while
    /// the run was going on (someone else's "stopped" with this run's id
    /// reached it, or one was forged in its name): the run is over on the
    /// drive's side, so it is not complete.
    DriveEndedRun,
}

/// Counters of one run of the loop. Nothing is hidden: every missed
/// deadline, lost or late frame is counted.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Commands sent (= periods run).
    pub periods: u64,
    /// Periods whose deadline was missed by a whole period or more: no
    /// Command went out for them (the grid stays absolute).
    pub missed_periods: u64,
    /// Wake-ups that were late by a whole period or more (each skipped one
    /// or more periods).
    pub overruns: u64,
    /// Periods whose Feedback did not arrive before its deadline.
    pub lost_feedback: u64,
    /// Feedbacks that arrived with an older sequence (late answers to a
    /// period already given up on).
    pub late_feedback: u64,
    /// Controller steps run (one per received Feedback).
    pub controller_steps: u64,
    /// Periods in which no Feedback was due: with two samples of actuation
    /// delay, period 0 (it steps on the Feedback of the Command before);
    /// never with one.
    pub no_feedback_due: u64,
    /// Periods whose Feedback arrived while the gates were off (Disabled,
    /// Ready, or Fault without a re-enable): the controller held, there was
    /// nothing to step. Every period but one that found the bus closed is
    /// stepped, lost, had none due or this: `periods = controller_steps +
    /// lost_feedback + no_feedback_due + held_with_gates_off`.
    pub held_with_gates_off: u64,
    /// Longest run of consecutive lost feedbacks.
    pub max_consecutive_lost: u32,
    /// Times the loop entered Fault (any code; docs/faults.md).
    pub fault_trips: u64,
    /// Watchdog trips the drive reported (new ones in its DriveStatus).
    pub drive_watchdog_trips: u64,
    /// Lost samples bridged by a step on the model's prediction of them
    /// (`DriveController::step_on_model`), while running, at most
    /// `max_coast` in a row.
    pub steps_on_model: u64,
    /// Periods the controller was coasted unpowered (the drive's gates were
    /// off): missed periods of overruns up to `max_coast`, and lost
    /// Feedbacks in a lost-feedback fault with `auto_reenable`.
    pub coasted_unpowered_periods: u64,
    /// Controller resyncs (`DriveController::resync`) after a gap longer
    /// than `max_coast`: an overrun, or a run of lost Feedbacks.
    pub controller_resyncs: u64,
    /// Times the loop left a lost-feedback fault by itself
    /// (`auto_reenable`).
    pub auto_reenables: u64,
    /// Acks dropped because the ack channel was full.
    pub acks_dropped: u64,
    /// Paced lockstep: the largest lag behind the paced grid, ns.
    pub max_lag_ns: u64,
    /// Frames that failed to decode (counted, ignored): the sum of the
    /// four classes below.
    pub bad_frames: u64,
    /// Frames whose CRC-16 did not match.
    pub bad_crc_frames: u64,
    /// Frames of a length other than 8.
    pub bad_length_frames: u64,
    /// Frames with a reserved bit set or a field value with no meaning.
    pub malformed_frames: u64,
    /// Frames on an id of no function of the protocol.
    pub unknown_id_frames: u64,
    /// Feedbacks for a period already answered (a duplicate or a forgery:
    /// the conflict is a fault).
    pub duplicate_feedback: u64,
    /// Feedbacks that answer no Command in flight (stale or forged):
    /// rejected.
    pub stale_feedback: u64,
    /// Feedbacks that latch another vector than the Command they claim to
    /// answer: rejected.
    pub inconsistent_feedback: u64,
    /// Feedbacks whose enabled bit contradicts the Command they answer.
    pub feedback_enable_mismatches: u64,
    /// DriveStatus frames with a repeated or stale sequence: rejected.
    pub stale_drive_status: u64,
    /// DriveStatus frames with a DC-bus jump beyond the slew bound:
    /// rejected.
    pub implausible_drive_status: u64,
    /// Frames from other nodes or of functions the controller does not use.
    pub ignored_frames: u64,
    /// Restarts of the drive seen while the loop ran (after the start-up
    /// handshake): a boot-up heartbeat with counter 0, or a heartbeat
    /// counter that went back. The loop announced itself again each time.
    pub drive_restarts: u64,
    /// Receive errors of the bus (other than closed).
    pub bus_errors: u64,
    /// Bus sends refused (queue full): the frame was not sent.
    pub send_failures: u64,
    /// Periods in which the endpoint reported receive-queue drops
    /// (SocketCAN SO_RXQ_OVFL; the frames are in `bus.rx_queue_full_drops`).
    pub rx_queue_overflows: u64,
    /// Telemetry samples dropped because the channel was full.
    pub telemetry_dropped: u64,
    /// Telemetry samples sent.
    pub telemetry_sent: u64,
    /// Commands taken off the command channel.
    pub commands_received: u64,
    /// Last DriveStatus of the drive.
    pub last_drive_status: Option<DriveStatus>,
    /// Drive heartbeats seen.
    pub drive_heartbeats: u64,
    /// Whether the drive acknowledged the end of the run (its heartbeat
    /// "stopped" echoing `run_id`).
    pub drive_acknowledged_stop: bool,
    /// The run id the loop announced (its heartbeats carry it).
    pub run_id: u16,
    /// How long the loop waited at most for the acknowledgement
    /// (`shutdown_timeout + periods * shutdown_timeout_per_period`).
    pub shutdown_wait: Duration,
    /// Drive heartbeats boot-up or "stopped" of another run id, seen while
    /// the loop waited for its own run's: ignored.
    pub foreign_run_heartbeats: u64,
    /// Why the loop ended.
    pub stop_reason: StopReason,
    /// What the real-time set-up was granted.
    pub realtime: RealtimeSetup,
    /// Lateness of each wake-up against its deadline (free-running).
    pub wake_latency: LatencyHistogram,
    /// |interval between consecutive wake-ups - period| (free-running).
    pub period_jitter: LatencyHistogram,
    /// Time from sending Command k to receiving Feedback k. With two
    /// samples of actuation delay, to taking it, in period k+1 or later:
    /// an upper bound of the round trip (at least the rest of period k).
    /// Empty in lockstep on a bus that answers inside `send`
    /// (`CanBus::answers_inline`): nothing travels, nothing is timed.
    pub round_trip: LatencyHistogram,
    /// The bus endpoint's own counters at the end.
    pub bus: BusStats,
    /// Wall-clock length of the periodic part, s.
    pub wall_time_s: f64,
}

impl LoopStats {
    /// Zero counters for a loop; its wake-ups are binned where they are
    /// timed (`timed_wakeups`: free-running, or lockstep with a pace), its
    /// round trips where they are timed (`timed_round_trips`: on every bus
    /// but one that answers inside `send` in lockstep). A histogram that
    /// is never recorded into has no bins (nothing to allocate and zero
    /// per loop: see [`LatencyHistogram::unbinned`]).
    pub(crate) fn for_loop(timed_wakeups: bool, timed_round_trips: bool) -> LoopStats {
        let histogram = |timed: bool| {
            if timed {
                LatencyHistogram::new()
            } else {
                LatencyHistogram::unbinned()
            }
        };
        LoopStats {
            wake_latency: histogram(timed_wakeups),
            period_jitter: histogram(timed_wakeups),
            round_trip: histogram(timed_round_trips),
            // The default's histograms are unbinned: nothing allocated.
            ..LoopStats::default()
        }
    }

    /// Counts what the recovery policy decided.
    pub(crate) fn count(&mut self, decision: &Decision) {
        match decision.action {
            Action::Step(_) => self.controller_steps += 1,
            Action::Reenable { .. } => {
                self.controller_steps += 1;
                self.auto_reenables += 1;
            }
            Action::StepOnModel => self.steps_on_model += 1,
            Action::CoastUnpowered { periods, .. } => self.coasted_unpowered_periods += periods,
            Action::Resync => self.controller_resyncs += 1,
            Action::Hold | Action::Enable { .. } => {}
        }
    }

    /// Counts a frame that failed to decode, by its class.
    pub(crate) fn count_bad_frame(&mut self, e: &DecodeError) {
        self.bad_frames += 1;
        match e {
            DecodeError::BadCrc { .. } => self.bad_crc_frames += 1,
            DecodeError::WrongLength { .. } => self.bad_length_frames += 1,
            DecodeError::UnknownId(_) => self.unknown_id_frames += 1,
            DecodeError::ReservedBitsSet
            | DecodeError::BadVector(_)
            | DecodeError::OutOfRange { .. } => self.malformed_frames += 1,
        }
    }

    /// The frame counters of the status snapshot.
    pub fn frame_counters(&self) -> FrameCounters {
        FrameCounters {
            bad_crc: self.bad_crc_frames,
            bad_length: self.bad_length_frames,
            malformed: self.malformed_frames,
            unknown_id: self.unknown_id_frames,
            stale_feedback: self.stale_feedback,
            duplicate_feedback: self.duplicate_feedback,
            inconsistent_feedback: self.inconsistent_feedback,
            feedback_enable_mismatches: self.feedback_enable_mismatches,
            stale_drive_status: self.stale_drive_status,
            implausible_drive_status: self.implausible_drive_status,
            ignored: self.ignored_frames,
            drive_restarts: self.drive_restarts,
        }
    }

    /// Percentiles of [`LoopStats::wake_latency`].
    pub fn wake_latency_percentiles(&self) -> Percentiles {
        self.wake_latency.percentiles()
    }

    /// Percentiles of [`LoopStats::period_jitter`].
    pub fn period_jitter_percentiles(&self) -> Percentiles {
        self.period_jitter.percentiles()
    }
}
