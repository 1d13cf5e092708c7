//! Every class of frame the loop rejects or sets aside is counted apart,
//! and the status snapshot carries each count (what `pmsmd status` shows).
//! One lockstep run: a forger on the in-process bus sends one frame of each
//! class it can make from what it hears; a hook on the drive's side changes
//! the bits of two of the drive's own Feedbacks.

mod common;

use common::forger::hear;
use pmsm_bus::{CanBus, FaultAction, IdFilter, RawFrame};
use pmsm_protocol::{crc16, DriveStatus, Frame, Function, NodeId};
use pmsm_rt::{FrameCounters, LoopStats, LoopStatus, RtConfig};

const PERIODS: u64 = 3000;
/// An id of no function of the protocol (function 0x12).
const UNKNOWN_ID: u16 = 0x123;

fn drive() -> NodeId {
    RtConfig::lockstep().node
}

/// One frame of each class, from what the forger hears of the drive.
fn forge(mut ep: pmsm_bus::InProcessEndpoint) {
    // The second status: the run is under way, the next is 400 periods
    // off (the first, of the boot-up, is followed at once by period 0's).
    let _ = hear(&mut ep, Function::DriveStatus);
    let Some((status_raw, Frame::DriveStatus(status))) = hear(&mut ep, Function::DriveStatus)
    else {
        return;
    };
    // The same DriveStatus again: a repeated sequence.
    let _ = ep.send(&status_raw);
    // A DriveStatus with one bit off: its CRC-16 fails.
    let mut bad_crc = status_raw;
    bad_crc.data[0] ^= 0x01;
    let _ = ep.send(&bad_crc);
    // Five bytes of a DriveStatus.
    let mut short = status_raw;
    short.len = 5;
    let _ = ep.send(&short);
    // A sealed DriveStatus with a reserved fault bit set: malformed.
    let mut reserved = status_raw;
    reserved.data[2] |= 0x40;
    let crc = crc16(reserved.id, &reserved.data[..6]);
    reserved.data[6..8].copy_from_slice(&crc.to_le_bytes());
    let _ = ep.send(&reserved);
    // An id no function uses.
    if let Some(raw) = RawFrame::new(UNKNOWN_ID, &[0; 8]) {
        let _ = ep.send(&raw);
    }
    // A sealed heartbeat of another node: not ours to act on.
    let other = NodeId::new(9).expect("node 9");
    let _ = ep.send(&Frame::Heartbeat(pmsm_protocol::Heartbeat::default()).encode(other));
    // A fresh sequence with the DC bus 211 V away: implausible. 64 ahead,
    // not 1: the forger runs free of the lockstep loop, and the drive's
    // own next status may reach the loop first (its +1 would make ours
    // stale); no more than 8 statuses come in the whole run.
    let mut low = DriveStatus {
        sequence: status.sequence.wrapping_add(64),
        ..status
    };
    low.set_dc_bus_v(100.0);
    let _ = ep.send(&Frame::DriveStatus(low).encode(drive()));
    // A copy of a Feedback right after the drive's: a second answer.
    for _ in 0..700 {
        if hear(&mut ep, Function::Feedback).is_none() {
            return;
        }
    }
    if let Some((raw, _)) = hear(&mut ep, Function::Feedback) {
        let _ = ep.send(&raw);
    }
}

/// Feedbacks 900..=903 of the drive latch V7 whatever was sent (with the
/// gates off since the first forgery's fault, V0 was); Feedback 1500 says
/// "enabled" while the loop keeps the gates off.
fn drive_hook() -> impl FnMut(&mut RawFrame) -> FaultAction {
    let mut n = 0u32;
    move |f: &mut RawFrame| {
        if matches!(Frame::decode(f), Ok((_, Frame::Feedback(_)))) {
            n += 1;
            if n == 1500 {
                f.data[6] |= 0b0001_0000;
            }
            if (900..=903).contains(&n) {
                f.data[6] |= 0b0000_1110;
            }
        }
        FaultAction::Deliver
    }
}

fn run() -> (LoopStats, LoopStatus) {
    // The loop also hears the unknown id and node 9's heartbeat (a real
    // bus filter passes what the loop cannot rule out by id alone).
    let extra = [IdFilter::exact(UNKNOWN_ID), IdFilter::exact(0x709)];
    let r = common::forger::run_with_forger(PERIODS, &extra, drive_hook(), forge);
    (r.stats, r.status)
}

#[test]
fn each_rejected_frame_class_is_counted_apart_and_in_the_status() {
    let (stats, status) = run();
    let f: FrameCounters = status.frames;
    println!("status frames {f:?}");
    assert_eq!(f.bad_crc, 1, "{stats:?}");
    assert_eq!(f.bad_length, 1, "{stats:?}");
    assert_eq!(f.malformed, 1, "{stats:?}");
    assert_eq!(f.unknown_id, 1, "{stats:?}");
    assert_eq!(status.bad_frames, 4);
    assert_eq!(f.stale_drive_status, 1, "{stats:?}");
    assert_eq!(f.implausible_drive_status, 1, "{stats:?}");
    assert_eq!(f.ignored, 1, "{stats:?}");
    assert!(f.duplicate_feedback >= 1, "{stats:?}");
    assert!(f.feedback_enable_mismatches >= 1, "{stats:?}");
    assert!(f.inconsistent_feedback >= 1, "{stats:?}");
    assert_eq!(f.drive_restarts, 0);
    // The snapshot is the loop's own count (nothing came after it).
    assert_eq!(f, stats.frame_counters());
    assert_eq!(status.bad_frames, stats.bad_frames);
}
