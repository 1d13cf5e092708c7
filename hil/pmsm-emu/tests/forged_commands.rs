//! Commands the drive must not act on although their CRC is valid: before
//! the controller's boot-up opened a run, and with a repeated or stale
//! sequence (a duplicate, a replay, a forgery). Each is counted, none
//! advances the plant or draws a Feedback.

use pmsm_core::VoltageVector;
use pmsm_emu::{EmuConfig, EmuMode, Emulator};
use pmsm_protocol::{Command, Frame, Heartbeat, NodeId, NodeState, RawFrame};

const PERIOD_NS: u64 = 50_000;

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

fn unbooted(mode: EmuMode, watchdog_periods: u32) -> Emulator {
    Emulator::new(EmuConfig {
        mode,
        watchdog_periods,
        ..EmuConfig::default()
    })
    .unwrap()
}

fn heartbeat(state: NodeState) -> RawFrame {
    Frame::Heartbeat(Heartbeat {
        state,
        counter: 0,
        run_id: 1,
        faults: pmsm_protocol::FaultFlags::NONE,
    })
    .encode(NodeId::CONTROLLER)
}

fn command(seq: u8) -> RawFrame {
    Frame::Command(Command::new(VoltageVector::V2, true, seq)).encode(node())
}

/// Feeds one frame; the Feedbacks it drew.
fn feedbacks(e: &mut Emulator, raw: &RawFrame, now_ns: u64) -> usize {
    let mut n = 0;
    e.handle_frame(raw, now_ns, &mut |f: &RawFrame| {
        n += usize::from(matches!(Frame::decode(f), Ok((_, Frame::Feedback(_)))));
        true
    })
    .unwrap();
    n
}

#[test]
fn commands_before_boot_up_and_after_stop_are_ignored() {
    for mode in [EmuMode::Lockstep, EmuMode::FreeRunning] {
        let mut e = unbooted(mode, 200);
        for k in 0..10u8 {
            assert_eq!(feedbacks(&mut e, &command(k), u64::from(k) * PERIOD_NS), 0);
        }
        assert_eq!(e.plant().time_s(), 0.0, "{mode:?}: the plant stayed put");
        assert_eq!(e.stats().commands_outside_run, 10);
        feedbacks(&mut e, &heartbeat(NodeState::BootUp), 10 * PERIOD_NS);
        assert_eq!(feedbacks(&mut e, &command(10), 11 * PERIOD_NS), 1);
        assert_eq!(feedbacks(&mut e, &command(11), 12 * PERIOD_NS), 1);
        feedbacks(&mut e, &heartbeat(NodeState::Stopped), 13 * PERIOD_NS);
        assert_eq!(feedbacks(&mut e, &command(12), 14 * PERIOD_NS), 0);
        assert_eq!(e.stats().commands_outside_run, 11, "{mode:?}");
    }
}

#[test]
fn repeated_and_stale_sequences_are_rejected_and_counted() {
    for mode in [EmuMode::Lockstep, EmuMode::FreeRunning] {
        let mut e = unbooted(mode, 200);
        feedbacks(&mut e, &heartbeat(NodeState::BootUp), 0);
        for k in 0..20u8 {
            assert_eq!(feedbacks(&mut e, &command(k), u64::from(k) * PERIOD_NS), 1);
        }
        let time_s = e.plant().time_s();
        let now = 20 * PERIOD_NS;
        // A repeat of the last, a replay of older ones (up to 128 back).
        assert_eq!(feedbacks(&mut e, &command(19), now), 0, "{mode:?}");
        assert_eq!(feedbacks(&mut e, &command(5), now), 0);
        assert_eq!(feedbacks(&mut e, &command(19u8.wrapping_sub(128)), now), 0);
        assert_eq!(e.plant().time_s(), time_s, "{mode:?}: nothing acted on");
        let s = e.stats();
        assert_eq!((s.repeated_commands, s.stale_sequence_commands), (1, 2));
        assert_eq!(s.sequence_gaps, 0);
        // The live stream goes on; a jump ahead is a gap, accepted.
        assert_eq!(feedbacks(&mut e, &command(20), now + PERIOD_NS), 1);
        assert_eq!(feedbacks(&mut e, &command(23), now + 2 * PERIOD_NS), 1);
        assert_eq!(e.stats().sequence_gaps, 1);
    }
}

#[test]
fn a_forged_jump_ahead_locks_out_the_live_stream_until_the_watchdog_trips() {
    // Lockstep: the watchdog counts Commands without a valid one.
    let watchdog = 5;
    let mut e = unbooted(EmuMode::Lockstep, watchdog);
    feedbacks(&mut e, &heartbeat(NodeState::BootUp), 0);
    for k in 0..10u8 {
        feedbacks(&mut e, &command(k), 0);
    }
    // A forged Command 100 ahead is accepted (a gap) ...
    assert_eq!(feedbacks(&mut e, &command(110), 0), 1);
    // ... so the controller's next ones are stale: rejected until the
    // watchdog trips (gates off, fault), which forgets the phase.
    for k in 10..10 + watchdog as u8 {
        assert_eq!(feedbacks(&mut e, &command(k), 0), 0);
    }
    assert_eq!(e.stats().watchdog_trips, 1);
    assert_eq!(e.stats().stale_sequence_commands, u64::from(watchdog));
    // Taken again after the trip, but the watchdog stays latched (enable
    // alone clears nothing); the next Command with the fault reset enables.
    let mut answer = |raw: &RawFrame| {
        let mut fb = None;
        e.handle_frame(raw, 0, &mut |f: &RawFrame| {
            if let Ok((_, Frame::Feedback(x))) = Frame::decode(f) {
                fb = Some(x);
            }
            true
        })
        .unwrap();
        fb.expect("the live stream is taken again after the trip")
    };
    let fb = answer(&command(15));
    assert!(!fb.enabled && fb.fault);
    let reset = Frame::Command(Command::new(VoltageVector::V2, true, 16).with_fault_reset())
        .encode(NodeId::new(1).unwrap());
    assert!(answer(&reset).enabled);
}
