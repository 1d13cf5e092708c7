//! What the loop checks of the drive's frames beyond their decoding: CAN
//! has no authentication, so a forged, replayed or duplicated frame that
//! decodes is caught by what contradicts it (docs/protocol.md, "What the
//! controller checks"):
//! - a Feedback must answer a Command the loop sent and that has no answer
//!   yet, and latch that Command's vector (V0 when the gates are off); a
//!   second answer for one period is a conflict;
//! - a DriveStatus must carry a fresh sequence, and a DC-bus voltage no
//!   further from the last accepted one than the bus capacitance allows.
//!
//! Fixed-size tables, no allocation: the loop body calls these.

use pmsm_core::{VoltageVector, SAMPLE_PERIOD_S};
use pmsm_protocol::{DriveStatus, Feedback, Freshness, FreshnessFilter};

/// The fastest a DC bus can move, V/s: |dV/dt| = |i_C| / C with at least
/// 2 mF of DC-link capacitance and at most 10 A of net capacitor current
/// (the inverter's current less the supply's) for the drives this loop
/// runs (Table 1 motor, 311 V bus): 5000 V/s, 100 V per 20 ms status
/// interval. A status further from the last accepted one than this over
/// the time between them is not a bus that moved: it is forged or corrupt.
pub const DC_BUS_MAX_SLEW_V_PER_S: f64 = 5000.0;

/// Slack on top of the slew, V: the 0.1 V quantisation and measurement
/// noise of two samples.
pub const DC_BUS_SLEW_SLACK_V: f64 = 2.0;

const OUTSTANDING: u8 = 1 << 4;
const ANSWERED: u8 = 1 << 5;
const ENABLE: u8 = 1 << 3;
const VECTOR: u8 = 0x07;

/// What a Feedback is to the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FeedbackVerdict {
    /// Answers a Command sent and not answered yet, consistently.
    Fresh {
        /// Whether that Command carried enable = 1.
        commanded_enable: bool,
    },
    /// A second answer for a period already answered: a duplicate or a
    /// forgery (one of the two is not the drive's).
    Duplicate,
    /// Answers no Command in flight (never sent, or not since the sequence
    /// wrapped): stale or forged.
    NotSent,
    /// Latches another vector than the Command it claims to answer.
    Inconsistent,
}

/// What a DriveStatus is to the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StatusVerdict {
    /// Fresh and plausible.
    Accepted,
    /// A repeated or stale sequence: rejected.
    Stale,
    /// A DC-bus jump beyond [`DC_BUS_MAX_SLEW_V_PER_S`]: rejected.
    Implausible,
}

/// The loop's memory of what it sent and accepted.
#[derive(Debug, Clone)]
pub(crate) struct FrameGuard {
    /// Per Command sequence: its vector (bits 0..=2), enable (bit 3), sent
    /// (bit 4), answered (bit 5).
    sent: [u8; 256],
    status_sequence: FreshnessFilter,
    /// The last accepted DC bus, V, and the period it came in.
    last_dc_bus: Option<(f64, u64)>,
}

impl FrameGuard {
    pub(crate) fn new() -> FrameGuard {
        FrameGuard {
            sent: [0; 256],
            status_sequence: FreshnessFilter::new(),
            last_dc_bus: None,
        }
    }

    /// Command `sequence` went out with `vector` and `enable`.
    pub(crate) fn sent(&mut self, sequence: u8, vector: VoltageVector, enable: bool) {
        let v = if enable { vector.index() & VECTOR } else { 0 };
        self.sent[usize::from(sequence)] = v | u8::from(enable) << 3 | OUTSTANDING;
    }

    /// Judges a Feedback that decoded; a fresh one is marked answered.
    pub(crate) fn feedback(&mut self, fb: &Feedback) -> FeedbackVerdict {
        let entry = &mut self.sent[usize::from(fb.sequence)];
        if *entry & OUTSTANDING == 0 {
            return FeedbackVerdict::NotSent;
        }
        if *entry & ANSWERED != 0 {
            return FeedbackVerdict::Duplicate;
        }
        // A drive that is not enabled has its gates off and reports V0.
        let want = if fb.enabled { *entry & VECTOR } else { 0 };
        if fb.latched_vector.index() != want {
            return FeedbackVerdict::Inconsistent;
        }
        *entry |= ANSWERED;
        FeedbackVerdict::Fresh {
            commanded_enable: *entry & ENABLE != 0,
        }
    }

    /// Whether a Feedback of `sequence` was already accepted (a second one
    /// is a conflict).
    pub(crate) fn answered(&self, sequence: u8) -> bool {
        self.sent[usize::from(sequence)] & ANSWERED != 0
    }

    /// The drive restarted: its DriveStatus sequence and DC bus start
    /// anew (what it sends now is not compared with what it sent before).
    pub(crate) fn drive_restarted(&mut self) {
        self.status_sequence = FreshnessFilter::new();
        self.last_dc_bus = None;
    }

    /// Judges a DriveStatus that decoded, received in `period`; an
    /// accepted one becomes the reference of the next.
    pub(crate) fn status(&mut self, s: &DriveStatus, period: u64) -> StatusVerdict {
        if !pmsm_protocol::freshness(self.status_sequence.last(), s.sequence).is_fresh() {
            self.status_sequence.check(s.sequence);
            return StatusVerdict::Stale;
        }
        let v = s.dc_bus_v();
        if let Some((before_v, at)) = self.last_dc_bus {
            let dt_s = period.saturating_sub(at).max(1) as f64 * SAMPLE_PERIOD_S;
            if (v - before_v).abs() > DC_BUS_MAX_SLEW_V_PER_S * dt_s + DC_BUS_SLEW_SLACK_V {
                return StatusVerdict::Implausible;
            }
        }
        let verdict = self.status_sequence.check(s.sequence);
        debug_assert!(matches!(
            verdict,
            Freshness::First | Freshness::Next | Freshness::Gap { .. }
        ));
        self.last_dc_bus = Some((v, period));
        StatusVerdict::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fb(seq: u8, v: VoltageVector, enabled: bool) -> Feedback {
        Feedback {
            latched_vector: v,
            enabled,
            sequence: seq,
            ..Feedback::default()
        }
    }

    #[test]
    fn one_answer_per_command_sent_with_its_vector() {
        let mut g = FrameGuard::new();
        assert_eq!(
            g.feedback(&fb(3, VoltageVector::V2, true)),
            FeedbackVerdict::NotSent
        );
        g.sent(3, VoltageVector::V2, true);
        assert_eq!(
            g.feedback(&fb(3, VoltageVector::V5, true)),
            FeedbackVerdict::Inconsistent
        );
        assert_eq!(
            g.feedback(&fb(3, VoltageVector::V2, true)),
            FeedbackVerdict::Fresh {
                commanded_enable: true
            }
        );
        assert!(g.answered(3));
        assert_eq!(
            g.feedback(&fb(3, VoltageVector::V2, true)),
            FeedbackVerdict::Duplicate
        );
        // A tripped drive answers an enabled Command with V0, not enabled.
        g.sent(4, VoltageVector::V6, true);
        assert_eq!(
            g.feedback(&fb(4, VoltageVector::V0, false)),
            FeedbackVerdict::Fresh {
                commanded_enable: true
            }
        );
        // Sending the sequence again (after 256 periods) opens it anew.
        g.sent(3, VoltageVector::V1, false);
        assert!(!g.answered(3));
    }

    #[test]
    fn statuses_must_be_fresh_and_the_bus_cannot_jump() {
        let mut g = FrameGuard::new();
        let mut s = DriveStatus::default();
        s.set_dc_bus_v(311.0);
        assert_eq!(g.status(&s, 0), StatusVerdict::Accepted);
        assert_eq!(g.status(&s, 10), StatusVerdict::Stale, "repeated");
        // 100 V one status interval (400 periods, 20 ms) later: 211 V in
        // 20 ms is beyond 5000 V/s.
        s.sequence = 1;
        s.set_dc_bus_v(100.0);
        assert_eq!(g.status(&s, 400), StatusVerdict::Implausible);
        // 60 V in 20 ms is a bus that moved.
        s.set_dc_bus_v(251.0);
        assert_eq!(g.status(&s, 400), StatusVerdict::Accepted);
        // The same 60 V back within one period is not.
        s.sequence = 2;
        s.set_dc_bus_v(311.0);
        assert_eq!(g.status(&s, 401), StatusVerdict::Implausible);
    }
}
