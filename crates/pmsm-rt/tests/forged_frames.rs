//! Frames from a third node that decode but are not the drive's: CAN has
//! no authentication, so the loop must catch what contradicts them and
//! enter a fault, never carry on as if nothing happened. A forger thread on
//! the in-process bus reads the drive's frames and sends its own; a fault
//! hook on the drive's side changes the drive's Feedback bits.

mod common;

use common::forger::hear;
use pmsm_bus::{CanBus, FaultAction, RawFrame};
use pmsm_protocol::{DriveStatus, Frame, Function, NodeId};
use pmsm_rt::{FaultCode, LoopState, LoopStats, RtConfig};

const PERIODS: u64 = 2000;

/// A lockstep run at 500 rpm, enabled, with `hook` on the drive's sends
/// and `forger` on its own endpoint (it hears Feedback and DriveStatus).
fn run(
    hook: impl FnMut(&mut RawFrame) -> FaultAction + Send + 'static,
    forger: impl FnOnce(pmsm_bus::InProcessEndpoint) + Send + 'static,
) -> (LoopStats, LoopState) {
    let r = common::forger::run_with_forger(PERIODS, &[], hook, forger);
    (r.stats, r.state)
}

fn the_drive() -> NodeId {
    RtConfig::lockstep().node
}

#[test]
fn a_forged_drive_status_saying_100_v_is_implausible_and_a_fault() {
    let (stats, state) = run(
        |_| FaultAction::Deliver,
        |mut ep| {
            // Wait for the drive's second status (the run is under way),
            // then forge one: a fresh sequence, valid CRC, 100 V. 64
            // ahead, not 1: this thread runs free of the lockstep loop, and
            // the drive's own next status may reach the loop first (its +1
            // would make ours stale). Were ours taken, every later real
            // status (behind it) would be stale.
            let _ = hear(&mut ep, Function::DriveStatus);
            let Some((_, Frame::DriveStatus(real))) = hear(&mut ep, Function::DriveStatus) else {
                return;
            };
            let mut forged = DriveStatus {
                sequence: real.sequence.wrapping_add(64),
                ..real
            };
            forged.set_dc_bus_v(100.0);
            let _ = ep.send(&Frame::DriveStatus(forged).encode(the_drive()));
        },
    );
    assert_eq!(stats.implausible_drive_status, 1, "{stats:?}");
    // Rejected before its sequence was taken: the real one still counts.
    assert_eq!(stats.stale_drive_status, 0);
    assert_eq!(stats.last_drive_status.map(|s| s.dc_bus_v()), Some(311.0));
    assert!(stats.fault_trips >= 1);
    assert_eq!(
        state.fault(),
        Some(FaultCode::DcBusImplausible),
        "{stats:?}"
    );
}

#[test]
fn a_replayed_feedback_is_a_second_answer_for_its_period_and_a_fault() {
    let (stats, state) = run(
        |_| FaultAction::Deliver,
        |mut ep| {
            // After 300 Feedbacks, send a copy of the next one: its
            // sequence matches, it decodes; it is the second answer.
            for _ in 0..300 {
                if hear(&mut ep, Function::Feedback).is_none() {
                    return;
                }
            }
            if let Some((raw, _)) = hear(&mut ep, Function::Feedback) {
                let _ = ep.send(&raw);
            }
        },
    );
    assert!(stats.duplicate_feedback >= 1, "{stats:?}");
    assert_eq!(state.fault(), Some(FaultCode::ConflictingFrames));
}

/// Sets `bits` of byte 6 (the angle word's bits 16..=23) of the Feedbacks
/// from the `from`-th on, clearing `clear`.
fn feedback_bits(from: u32, set: u8, clear: u8) -> impl FnMut(&mut RawFrame) -> FaultAction {
    let mut n = 0u32;
    move |f: &mut RawFrame| {
        if matches!(Frame::decode(f), Ok((_, Frame::Feedback(_)))) {
            n += 1;
            if n >= from {
                f.data[6] = (f.data[6] & !clear) | set;
            }
        }
        FaultAction::Deliver
    }
}

#[test]
fn the_feedbacks_fault_bit_is_honoured() {
    // Word bit 21 (byte 6 bit 5): the drive reports a latched fault.
    let (_, state) = run(feedback_bits(500, 1 << 5, 0), |_| {});
    assert_eq!(state.fault(), Some(FaultCode::DriveReportedFault));
}

#[test]
fn a_feedback_saying_not_enabled_while_the_loop_enables_is_flagged() {
    // Word bit 20 (enabled) cleared and the latched vector (bits 17..=19,
    // byte 6 bits 1..=3) V0, as a drive with its gates off reports.
    let (stats, state) = run(feedback_bits(500, 0, 0b0001_1110), |_| {});
    assert!(stats.feedback_enable_mismatches >= 1, "{stats:?}");
    assert_eq!(state.fault(), Some(FaultCode::DriveEnableMismatch));
}

#[test]
fn a_feedback_latching_another_vector_than_commanded_is_rejected() {
    // Enabled, but the latched vector forced to V7 whatever was sent: a
    // period whose Command carried another vector gets no valid answer.
    // Only the last few periods: each rejected one waits out the timeout.
    let (stats, _) = run(feedback_bits(1995, 0b0000_1110, 0), |_| {});
    assert!(stats.inconsistent_feedback >= 1, "{stats:?}");
    assert!(stats.lost_feedback >= stats.inconsistent_feedback);
}
