//! The live status of a running loop: a snapshot the loop publishes every
//! `status_every_periods` without a lock or an allocation (a seqlock of
//! atomics), readable at any time from any thread, and the heartbeat
//! counter a watchdog checks.

use crate::command::CommandId;
use crate::histogram::Percentiles;
use crate::state::{FaultCode, LoopState, Refusal};
use crate::supervisor::{FaultSet, FaultSnapshot, FirstFault, Warnings};
use core::sync::atomic::{fence, AtomicU64, Ordering};
use pmsm_bus::BusStats;
use pmsm_control::ControllerKind;
use std::sync::Arc;

/// The bus endpoint's counters, as of the snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusCounters {
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Frames lost because the endpoint's receive queue was full.
    pub rx_queue_full_drops: u64,
    /// Sends refused because the transmit queue was full.
    pub tx_queue_full: u64,
}

impl From<&BusStats> for BusCounters {
    fn from(s: &BusStats) -> BusCounters {
        BusCounters {
            frames_sent: s.frames_sent,
            frames_received: s.frames_received,
            rx_queue_full_drops: s.rx_queue_full_drops,
            tx_queue_full: s.tx_queue_full,
        }
    }
}

/// What the loop rejected or set aside of the frames it received, class by
/// class (the `LoopStats` counters of the same names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameCounters {
    /// Frames whose CRC-16 did not match (`LoopStats::bad_crc_frames`).
    pub bad_crc: u64,
    /// Frames of a length other than 8 (`LoopStats::bad_length_frames`).
    pub bad_length: u64,
    /// Frames with a reserved bit set or a field value with no meaning
    /// (`LoopStats::malformed_frames`).
    pub malformed: u64,
    /// Frames on an id of no function of the protocol
    /// (`LoopStats::unknown_id_frames`).
    pub unknown_id: u64,
    /// Feedbacks answering no Command in flight: stale or forged, rejected.
    pub stale_feedback: u64,
    /// Second Feedbacks for a period already answered (a conflict: fault).
    pub duplicate_feedback: u64,
    /// Feedbacks latching another vector than their Command: rejected.
    pub inconsistent_feedback: u64,
    /// Feedbacks whose enabled bit contradicts their Command.
    pub feedback_enable_mismatches: u64,
    /// DriveStatus frames with a repeated or stale sequence: rejected.
    pub stale_drive_status: u64,
    /// DriveStatus frames with a DC-bus jump beyond the slew bound:
    /// rejected.
    pub implausible_drive_status: u64,
    /// Frames of other nodes, or of functions the controller does not use.
    pub ignored: u64,
    /// Restarts of the drive seen while the loop ran (its boot-up, or its
    /// heartbeat counter going back).
    pub drive_restarts: u64,
}

/// One snapshot of the loop (see `LoopStats` for what each counter counts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopStatus {
    /// The period it was published in (0 before the first).
    pub period: u64,
    /// Commands sent so far.
    pub periods: u64,
    /// Late wake-ups of a whole period or more.
    pub overruns: u64,
    /// Periods skipped by overruns.
    pub missed_periods: u64,
    /// Feedbacks that missed their deadline.
    pub lost_feedback: u64,
    /// Feedbacks that came after their deadline.
    pub late_feedback: u64,
    /// Frames that failed to decode (the sum of `frames.bad_crc`,
    /// `bad_length`, `malformed` and `unknown_id`).
    pub bad_frames: u64,
    /// The frames rejected or set aside, class by class.
    pub frames: FrameCounters,
    /// Receive errors of the bus.
    pub bus_errors: u64,
    /// Sends the bus refused.
    pub send_failures: u64,
    /// Telemetry samples dropped (channel full).
    pub telemetry_dropped: u64,
    /// Acks dropped (channel full).
    pub acks_dropped: u64,
    /// Lost samples bridged by a step on the model.
    pub steps_on_model: u64,
    /// Periods coasted unpowered.
    pub coasted_unpowered_periods: u64,
    /// Resyncs after gaps longer than `max_coast`.
    pub controller_resyncs: u64,
    /// Entries into Fault.
    pub fault_trips: u64,
    /// Controller steps run.
    pub controller_steps: u64,
    /// Periods with no Feedback due (two samples of delay: period 0).
    pub no_feedback_due: u64,
    /// Periods whose Feedback came while the gates were off (the
    /// controller held; `LoopStats::held_with_gates_off`).
    pub held_with_gates_off: u64,
    /// The drive state.
    pub state: LoopState,
    /// Id of the last command the loop applied (0: none yet).
    pub last_applied_id: CommandId,
    /// Id of the last command the loop refused (0: none yet).
    pub last_refused_id: CommandId,
    /// Why it was refused.
    pub last_refusal: Option<Refusal>,
    /// The speed set-point, rpm.
    pub speed_setpoint_rpm: f64,
    /// The (ramped) speed reference, rpm.
    pub speed_ref_rpm: f64,
    /// The controller's speed estimate, rpm.
    pub speed_rpm: f64,
    /// The torque reference, N m.
    pub torque_ref_nm: f64,
    /// The load stand's measured torque, N m.
    pub load_measured_nm: f64,
    /// The speed controller running.
    pub controller: ControllerKind,
    /// Wake-up latency since the start (refreshed at least every 100 ms).
    pub wake_latency: Percentiles,
    /// Paced lockstep: how far behind its grid this period started, ns.
    pub lag_ns: u64,
    /// Paced lockstep: the largest lag so far, ns.
    pub max_lag_ns: u64,
    /// The bus endpoint's counters.
    pub bus: BusCounters,
    /// The fault conditions present in the last period.
    pub active_faults: FaultSet,
    /// Every fault tripped since the last clear.
    pub latched_faults: FaultSet,
    /// The limits acting in the last period (non-latching).
    pub warnings: Warnings,
    /// The first fault since the last clear, with the signals when it
    /// latched.
    pub first_fault: Option<FirstFault>,
}

impl LoopStatus {
    /// Before the first period, with `controller` running.
    pub(crate) fn initial(controller: ControllerKind) -> LoopStatus {
        LoopStatus {
            period: 0,
            periods: 0,
            overruns: 0,
            missed_periods: 0,
            lost_feedback: 0,
            late_feedback: 0,
            bad_frames: 0,
            frames: FrameCounters::default(),
            bus_errors: 0,
            send_failures: 0,
            telemetry_dropped: 0,
            acks_dropped: 0,
            steps_on_model: 0,
            coasted_unpowered_periods: 0,
            controller_resyncs: 0,
            controller_steps: 0,
            no_feedback_due: 0,
            held_with_gates_off: 0,
            fault_trips: 0,
            state: LoopState::Disabled,
            last_applied_id: 0,
            last_refused_id: 0,
            last_refusal: None,
            speed_setpoint_rpm: 0.0,
            speed_ref_rpm: 0.0,
            speed_rpm: 0.0,
            torque_ref_nm: 0.0,
            load_measured_nm: 0.0,
            controller,
            wake_latency: Percentiles::default(),
            lag_ns: 0,
            max_lag_ns: 0,
            bus: BusCounters::default(),
            active_faults: FaultSet::EMPTY,
            latched_faults: FaultSet::EMPTY,
            warnings: Warnings::default(),
            first_fault: None,
        }
    }

    fn to_words(self) -> [u64; WORDS] {
        let p = self.wake_latency;
        let first = self.first_fault;
        let snap = first.map(|f| f.snapshot).unwrap_or_default();
        let f = self.frames;
        [
            self.period,
            self.periods,
            self.overruns,
            self.missed_periods,
            self.lost_feedback,
            self.late_feedback,
            self.bad_frames,
            self.bus_errors,
            self.send_failures,
            self.telemetry_dropped,
            self.acks_dropped,
            self.steps_on_model,
            self.coasted_unpowered_periods,
            self.controller_resyncs,
            self.fault_trips,
            state_word(self.state),
            self.last_applied_id,
            self.last_refused_id,
            refusal_word(self.last_refusal),
            self.speed_setpoint_rpm.to_bits(),
            self.speed_ref_rpm.to_bits(),
            self.speed_rpm.to_bits(),
            self.torque_ref_nm.to_bits(),
            self.load_measured_nm.to_bits(),
            controller_word(self.controller),
            p.count,
            p.p50_ns,
            p.p99_ns,
            p.p999_ns,
            p.max_ns,
            self.lag_ns,
            self.max_lag_ns,
            self.bus.frames_sent,
            self.bus.frames_received,
            self.bus.rx_queue_full_drops,
            self.bus.tx_queue_full,
            p.overflow,
            self.controller_steps,
            self.no_feedback_due,
            self.held_with_gates_off,
            u64::from(self.active_faults.0),
            u64::from(self.latched_faults.0),
            u64::from(self.warnings.0),
            first.map_or(0, |f| u64::from(f.code.code())),
            snap.period,
            snap.speed_rpm.to_bits(),
            snap.speed_ref_rpm.to_bits(),
            snap.i_a_a.to_bits(),
            snap.i_b_a.to_bits(),
            snap.torque_nm.to_bits(),
            snap.torque_ref_nm.to_bits(),
            snap.flux_wb.to_bits(),
            snap.dc_bus_v.to_bits(),
            f.bad_crc,
            f.bad_length,
            f.malformed,
            f.unknown_id,
            f.stale_feedback,
            f.duplicate_feedback,
            f.inconsistent_feedback,
            f.feedback_enable_mismatches,
            f.stale_drive_status,
            f.implausible_drive_status,
            f.ignored,
            f.drive_restarts,
        ]
    }

    fn from_words(w: &[u64; WORDS]) -> LoopStatus {
        LoopStatus {
            period: w[0],
            periods: w[1],
            overruns: w[2],
            missed_periods: w[3],
            lost_feedback: w[4],
            late_feedback: w[5],
            bad_frames: w[6],
            frames: FrameCounters {
                bad_crc: w[53],
                bad_length: w[54],
                malformed: w[55],
                unknown_id: w[56],
                stale_feedback: w[57],
                duplicate_feedback: w[58],
                inconsistent_feedback: w[59],
                feedback_enable_mismatches: w[60],
                stale_drive_status: w[61],
                implausible_drive_status: w[62],
                ignored: w[63],
                drive_restarts: w[64],
            },
            bus_errors: w[7],
            send_failures: w[8],
            telemetry_dropped: w[9],
            acks_dropped: w[10],
            steps_on_model: w[11],
            coasted_unpowered_periods: w[12],
            controller_resyncs: w[13],
            controller_steps: w[37],
            no_feedback_due: w[38],
            held_with_gates_off: w[39],
            fault_trips: w[14],
            state: state_of_word(w[15]),
            last_applied_id: w[16],
            last_refused_id: w[17],
            last_refusal: refusal_of_word(w[18]),
            speed_setpoint_rpm: f64::from_bits(w[19]),
            speed_ref_rpm: f64::from_bits(w[20]),
            speed_rpm: f64::from_bits(w[21]),
            torque_ref_nm: f64::from_bits(w[22]),
            load_measured_nm: f64::from_bits(w[23]),
            controller: controller_of_word(w[24]),
            wake_latency: Percentiles {
                count: w[25],
                p50_ns: w[26],
                p99_ns: w[27],
                p999_ns: w[28],
                max_ns: w[29],
                overflow: w[36],
            },
            lag_ns: w[30],
            max_lag_ns: w[31],
            bus: BusCounters {
                frames_sent: w[32],
                frames_received: w[33],
                rx_queue_full_drops: w[34],
                tx_queue_full: w[35],
            },
            active_faults: FaultSet(w[40] as u32),
            latched_faults: FaultSet(w[41] as u32),
            warnings: Warnings(w[42] as u32),
            first_fault: FaultCode::from_code(w[43] as u16).map(|code| FirstFault {
                code,
                snapshot: FaultSnapshot {
                    period: w[44],
                    speed_rpm: f64::from_bits(w[45]),
                    speed_ref_rpm: f64::from_bits(w[46]),
                    i_a_a: f64::from_bits(w[47]),
                    i_b_a: f64::from_bits(w[48]),
                    torque_nm: f64::from_bits(w[49]),
                    torque_ref_nm: f64::from_bits(w[50]),
                    flux_wb: f64::from_bits(w[51]),
                    dc_bus_v: f64::from_bits(w[52]),
                },
            }),
        }
    }
}

const WORDS: usize = 65;

/// The state as one word: the state's index, the fault code above it.
pub(crate) fn state_word(s: LoopState) -> u64 {
    match s {
        LoopState::Disabled => 0,
        LoopState::Ready => 1,
        LoopState::Running => 2,
        LoopState::QuickStop => 3,
        LoopState::Fault(code) => 4 | u64::from(code.code()) << 8,
    }
}

pub(crate) fn state_of_word(w: u64) -> LoopState {
    match w & 0xFF {
        1 => LoopState::Ready,
        2 => LoopState::Running,
        3 => LoopState::QuickStop,
        4 => match FaultCode::from_code((w >> 8) as u16) {
            Some(code) => LoopState::Fault(code),
            None => LoopState::Disabled,
        },
        _ => LoopState::Disabled,
    }
}

fn refusal_word(r: Option<Refusal>) -> u64 {
    match r {
        None => 0,
        Some(Refusal::QuickStopActive) => 2,
        Some(Refusal::FaultLatched(code)) => 1 | u64::from(code.code()) << 8,
        Some(Refusal::FaultActive(code)) => 3 | u64::from(code.code()) << 8,
    }
}

fn refusal_of_word(w: u64) -> Option<Refusal> {
    match w & 0xFF {
        1 => FaultCode::from_code((w >> 8) as u16).map(Refusal::FaultLatched),
        2 => Some(Refusal::QuickStopActive),
        3 => FaultCode::from_code((w >> 8) as u16).map(Refusal::FaultActive),
        _ => None,
    }
}

fn controller_word(c: ControllerKind) -> u64 {
    ControllerKind::ALL
        .iter()
        .position(|k| *k == c)
        .unwrap_or_default() as u64
}

fn controller_of_word(w: u64) -> ControllerKind {
    ControllerKind::ALL
        .get(w as usize)
        .copied()
        .unwrap_or(ControllerKind::ALL[0])
}

/// The loop's side: one writer (the loop thread), any number of readers.
#[derive(Debug)]
pub(crate) struct StatusBoard {
    /// Commands sent: the heartbeat, stored every period.
    periods: AtomicU64,
    /// The drive state, stored on every change.
    state: AtomicU64,
    /// Odd while the loop writes `words`.
    sequence: AtomicU64,
    words: [AtomicU64; WORDS],
}

impl StatusBoard {
    pub(crate) fn new(initial: &LoopStatus) -> StatusBoard {
        let board = StatusBoard {
            periods: AtomicU64::new(0),
            state: AtomicU64::new(state_word(initial.state)),
            sequence: AtomicU64::new(0),
            words: core::array::from_fn(|_| AtomicU64::new(0)),
        };
        board.publish(initial);
        board
    }

    pub(crate) fn store_periods(&self, periods: u64) {
        self.periods.store(periods, Ordering::Relaxed);
    }

    pub(crate) fn store_state(&self, s: LoopState) {
        self.state.store(state_word(s), Ordering::Relaxed);
    }

    /// Writes a snapshot: no lock, no allocation (one writer only).
    pub(crate) fn publish(&self, status: &LoopStatus) {
        let words = status.to_words();
        let seq = self.sequence.load(Ordering::Relaxed);
        self.sequence.store(seq.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, w) in self.words.iter().zip(words) {
            slot.store(w, Ordering::Relaxed);
        }
        self.sequence.store(seq.wrapping_add(2), Ordering::Release);
    }

    fn read(&self) -> LoopStatus {
        loop {
            let before = self.sequence.load(Ordering::Acquire);
            if before & 1 == 1 {
                core::hint::spin_loop();
                continue;
            }
            let mut words = [0u64; WORDS];
            for (w, slot) in words.iter_mut().zip(&self.words) {
                *w = slot.load(Ordering::Relaxed);
            }
            fence(Ordering::Acquire);
            if self.sequence.load(Ordering::Relaxed) == before {
                return LoopStatus::from_words(&words);
            }
        }
    }
}

/// A reader of the loop's status, for any thread (cheap to clone).
#[derive(Debug, Clone)]
pub struct StatusReader {
    board: Arc<StatusBoard>,
}

impl StatusReader {
    pub(crate) fn new(board: Arc<StatusBoard>) -> StatusReader {
        StatusReader { board }
    }

    /// The last snapshot. Never waits for the loop, but retries while the
    /// loop is writing one (a few hundred nanoseconds).
    pub fn status(&self) -> LoopStatus {
        self.board.read()
    }

    /// Commands sent so far, stored every period: the loop's heartbeat
    /// (a watchdog feeds only while it moves).
    pub fn periods_done(&self) -> u64 {
        self.board.periods.load(Ordering::Relaxed)
    }

    /// The drive state, as of the last change.
    pub fn state(&self) -> LoopState {
        state_of_word(self.board.state.load(Ordering::Relaxed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_status() -> LoopStatus {
        LoopStatus {
            period: 7,
            periods: 8,
            lost_feedback: 3,
            state: LoopState::Fault(FaultCode::HeartbeatLost),
            last_applied_id: 42,
            last_refused_id: 43,
            last_refusal: Some(Refusal::FaultLatched(FaultCode::HeartbeatLost)),
            speed_setpoint_rpm: 1000.0,
            speed_ref_rpm: -12.5,
            speed_rpm: f64::NAN,
            controller: ControllerKind::FtcFtdoPlus,
            wake_latency: Percentiles {
                count: 9,
                p50_ns: 100,
                p99_ns: 200,
                p999_ns: 300,
                max_ns: 400,
                overflow: 1,
            },
            max_lag_ns: 5,
            held_with_gates_off: 12,
            frames: FrameCounters {
                bad_crc: 1,
                bad_length: 2,
                malformed: 3,
                unknown_id: 4,
                stale_feedback: 5,
                duplicate_feedback: 6,
                inconsistent_feedback: 7,
                feedback_enable_mismatches: 8,
                stale_drive_status: 9,
                implausible_drive_status: 10,
                ignored: 11,
                drive_restarts: 12,
            },
            bus: BusCounters {
                frames_sent: 11,
                ..BusCounters::default()
            },
            active_faults: FaultSet(0b101),
            latched_faults: FaultSet(1 << 8),
            warnings: Warnings(0b11),
            first_fault: Some(FirstFault {
                code: FaultCode::OverCurrent,
                snapshot: FaultSnapshot {
                    period: 6,
                    speed_rpm: 900.0,
                    speed_ref_rpm: 1000.0,
                    i_a_a: 26.0,
                    i_b_a: -13.0,
                    torque_nm: 3.9,
                    torque_ref_nm: 4.0,
                    flux_wb: 0.09,
                    dc_bus_v: 311.0,
                },
            }),
            ..LoopStatus::initial(ControllerKind::Pi)
        }
    }

    #[test]
    fn a_snapshot_reads_back_as_written() {
        let s = sample_status();
        let board = StatusBoard::new(&LoopStatus::initial(ControllerKind::PEso));
        let reader = StatusReader::new(Arc::new(board));
        assert_eq!(reader.status().controller, ControllerKind::PEso);
        reader.board.publish(&s);
        let back = reader.status();
        assert!(back.speed_rpm.is_nan());
        assert_eq!(
            LoopStatus {
                speed_rpm: 0.0,
                ..back
            },
            LoopStatus {
                speed_rpm: 0.0,
                ..s
            }
        );
        for state in [
            LoopState::Disabled,
            LoopState::Ready,
            LoopState::Running,
            LoopState::QuickStop,
            LoopState::Fault(FaultCode::BusClosed),
        ] {
            assert_eq!(state_of_word(state_word(state)), state);
        }
        for r in [
            None,
            Some(Refusal::QuickStopActive),
            Some(Refusal::FaultActive(FaultCode::InterfaceDown)),
            Some(Refusal::FaultLatched(FaultCode::TxOverrun)),
        ] {
            assert_eq!(refusal_of_word(refusal_word(r)), r);
        }
    }

    #[test]
    fn readers_never_see_a_torn_snapshot() {
        // The writer publishes snapshots whose counters all equal one n;
        // a reader must never see two different values in one snapshot.
        let board = Arc::new(StatusBoard::new(&LoopStatus::initial(ControllerKind::Pi)));
        let reader = StatusReader::new(Arc::clone(&board));
        let writer = std::thread::spawn(move || {
            for n in 1..=20_000u64 {
                let s = LoopStatus {
                    period: n,
                    periods: n,
                    overruns: n,
                    bus: BusCounters {
                        tx_queue_full: n,
                        ..BusCounters::default()
                    },
                    ..LoopStatus::initial(ControllerKind::Pi)
                };
                board.publish(&s);
            }
        });
        let mut last = 0;
        while last < 20_000 {
            let s = reader.status();
            assert_eq!(s.period, s.periods);
            assert_eq!(s.period, s.overruns);
            assert_eq!(s.period, s.bus.tx_queue_full);
            assert!(s.period >= last, "snapshots go forward");
            last = s.period;
        }
        writer.join().unwrap();
    }
}
