//! The emulator's protocol handling, frame by frame, without a bus.

use pmsm_core::{VoltageVector, SAMPLE_PERIOD_S};
use pmsm_emu::{EmuConfig, EmuMode, Emulator, Event};
use pmsm_plant::{LoadEvent as PlantLoad, Plant, PlantConfig};
use pmsm_protocol::{
    Command, DriveState, FaultFlags, Frame, Heartbeat, LoadCommand, LoadInstant, NodeId, NodeState,
    RawFrame,
};

const PERIOD_NS: u64 = 50_000;

fn node() -> NodeId {
    NodeId::new(1).unwrap()
}

/// An emulator whose run the controller's boot-up heartbeat opened (the
/// drive acts on Commands only inside a run).
fn emu(mode: EmuMode, watchdog_periods: u32) -> Emulator {
    let mut e = unbooted(mode, watchdog_periods);
    e.handle_frame(&heartbeat(NodeState::BootUp), 0, &mut |_: &RawFrame| true)
        .unwrap();
    e
}

fn unbooted(mode: EmuMode, watchdog_periods: u32) -> Emulator {
    Emulator::new(EmuConfig {
        mode,
        watchdog_periods,
        trace_capacity: 10_000,
        ..EmuConfig::default()
    })
    .unwrap()
}

/// Feeds one frame, returns the decoded frames the emulator sent.
fn feed(e: &mut Emulator, raw: &RawFrame, now_ns: u64) -> (Event, Vec<Frame>) {
    let mut out = Vec::new();
    let ev = e
        .handle_frame(raw, now_ns, &mut |f: &RawFrame| {
            out.push(Frame::decode(f).expect("the emulator sends valid frames").1);
            true
        })
        .unwrap();
    (ev, out)
}

fn command(v: VoltageVector, enable: bool, seq: u8) -> RawFrame {
    Frame::Command(Command::new(v, enable, seq)).encode(node())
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

fn feedback_of(frames: &[Frame]) -> pmsm_protocol::Feedback {
    frames
        .iter()
        .find_map(|f| match f {
            Frame::Feedback(fb) => Some(*fb),
            _ => None,
        })
        .expect("a Feedback")
}

#[test]
fn lockstep_commands_reproduce_the_plant_period_by_period() {
    let mut e = emu(EmuMode::Lockstep, 200);
    let mut plant = Plant::new(PlantConfig::default());
    let vectors = [
        VoltageVector::V0,
        VoltageVector::V2,
        VoltageVector::V3,
        VoltageVector::V1,
    ];
    for k in 0..400u32 {
        // Command k carries v_{k-1}; the plant advanced once per earlier
        // command, latching that vector.
        let v = vectors[(k as usize / 7) % 4];
        let (_, out) = feed(&mut e, &command(v, true, k as u8), u64::from(k) * 999);
        if k > 0 {
            plant.advance_period(v);
        } else {
            plant.advance(0.0, v);
        }
        let fb = feedback_of(&out);
        let want = Frame::Feedback(pmsm_protocol::Feedback::from_sample(
            &plant.sample(),
            v,
            true,
            false,
            k as u8,
        ));
        assert_eq!(Frame::Feedback(fb), want, "k = {k}");
        assert_eq!(e.plant().state(), plant.state(), "k = {k}");
    }
    assert_eq!(e.stats().commands, 400);
    // Status at k = 0 and every 400 periods; load feedback every 20.
}

#[test]
fn malformed_frames_are_counted_and_change_nothing() {
    let mut e = emu(EmuMode::Lockstep, 200);
    feed(&mut e, &command(VoltageVector::V0, true, 0), 0);
    let before = e.plant().state();
    let mut bad_crc = command(VoltageVector::V1, true, 1);
    bad_crc.data[7] ^= 0x55;
    let short = RawFrame::new(0x011, &[0x09, 1]).unwrap();
    let mut reserved = command(VoltageVector::V1, true, 1);
    reserved.data[3] = 1;
    let bad_load = RawFrame::new(0x031, &[0xFF; 8]).unwrap();
    for raw in [bad_crc, short, reserved, bad_load] {
        let (ev, out) = feed(&mut e, &raw, 10);
        assert_eq!(ev, Event::None);
        assert!(out.is_empty(), "no answer to a bad frame");
    }
    assert_eq!(e.stats().bad_frames, 4);
    assert_eq!(e.plant().state(), before);
    // Frames of other nodes and unknown ids are ignored, not bad.
    feed(
        &mut e,
        &command(VoltageVector::V1, true, 1).with_id(0x012),
        10,
    );
    feed(&mut e, &RawFrame::new(0x7FF, &[0; 8]).unwrap(), 10);
    assert_eq!(e.stats().bad_frames, 4);
    assert_eq!(e.stats().ignored_frames, 2);
    // The next good Command carries on. Bad frames are an event DriveStatus
    // reports, not a latched fault: Feedback's fault bit stays clear (the
    // loop trips on it).
    let (_, out) = feed(&mut e, &command(VoltageVector::V1, true, 1), 20);
    assert!(
        !feedback_of(&out).fault,
        "an event bit is not a latched fault"
    );
}

trait WithId {
    fn with_id(self, id: u16) -> RawFrame;
}

impl WithId for RawFrame {
    fn with_id(mut self, id: u16) -> RawFrame {
        self.id = id;
        self
    }
}

#[test]
fn lockstep_watchdog_counts_undecodable_commands_then_resumes_only_on_a_fault_reset() {
    let mut e = emu(EmuMode::Lockstep, 3);
    feed(&mut e, &command(VoltageVector::V2, true, 0), 0);
    let mut bad = command(VoltageVector::V2, true, 1);
    bad.data[7] ^= 1;
    for _ in 0..3 {
        feed(&mut e, &bad, 0);
    }
    assert_eq!(e.stats().watchdog_trips, 1);
    assert!(e.plant().state().gates_off, "a trip blocks the gates");
    // A disabled command does not resume, nor does an enabled one (a stale
    // command must not run the motor again); one with the fault reset does.
    let (_, out) = feed(&mut e, &command(VoltageVector::V2, false, 1), 0);
    let fb = feedback_of(&out);
    assert!(!fb.enabled && fb.fault);
    let (_, out) = feed(&mut e, &command(VoltageVector::V3, true, 2), 0);
    let fb = feedback_of(&out);
    assert!(!fb.enabled && fb.fault, "enable alone clears nothing");
    let reset = Frame::Command(Command::new(VoltageVector::V3, true, 3).with_fault_reset())
        .encode(NodeId::new(1).unwrap());
    let (_, out) = feed(&mut e, &reset, 0);
    let fb = feedback_of(&out);
    assert!(fb.enabled);
    assert_eq!(fb.latched_vector, VoltageVector::V3);
}

#[test]
fn free_running_watchdog_trips_on_silence_and_advances_by_the_clock() {
    let mut e = emu(EmuMode::FreeRunning, 4);
    let sent = std::cell::RefCell::new(Vec::new());
    let mut send = |f: &RawFrame| {
        sent.borrow_mut().push(Frame::decode(f).unwrap().1);
        true
    };
    e.handle_frame(&command(VoltageVector::V0, true, 0), 1_000_000, &mut send)
        .unwrap();
    e.handle_frame(
        &command(VoltageVector::V2, true, 1),
        1_000_000 + PERIOD_NS,
        &mut send,
    )
    .unwrap();
    // Two and a half periods later (free-running: wall-clock dt).
    e.handle_frame(
        &command(VoltageVector::V2, true, 2),
        1_000_000 + 7 * PERIOD_NS / 2,
        &mut send,
    )
    .unwrap();
    let t = e.plant().time_s();
    assert!((t - 3.5 * SAMPLE_PERIOD_S).abs() < 1e-12, "plant at {t}");
    e.tick(1_000_000 + 7 * PERIOD_NS, &mut send).unwrap();
    assert_eq!(
        e.stats().watchdog_trips,
        0,
        "3.5 periods of silence: not yet"
    );
    e.tick(1_000_000 + 8 * PERIOD_NS, &mut send).unwrap();
    assert_eq!(e.stats().watchdog_trips, 1);
    assert!(e.plant().state().gates_off, "a trip blocks the gates");
    assert!((e.plant().time_s() - 8.0 * SAMPLE_PERIOD_S).abs() < 1e-12);
    let status = sent.borrow().iter().rev().find_map(|f| match f {
        Frame::DriveStatus(s) => Some(*s),
        _ => None,
    });
    assert!(status.is_some(), "status frames flow on the wall clock");
    e.tick(1_000_000 + 2000 * PERIOD_NS, &mut send).unwrap();
    let status = sent
        .borrow()
        .iter()
        .rev()
        .find_map(|f| match f {
            Frame::DriveStatus(s) => Some(*s),
            _ => None,
        })
        .unwrap();
    assert!(status.faults.contains(FaultFlags::WATCHDOG));
    assert_eq!(status.state, DriveState::Safe);
    assert_eq!(status.watchdog_trips, 1);
}

#[test]
fn load_command_acts_from_the_boundary_of_the_next_command() {
    // Offline: a step scheduled at t_5.
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .load_stand()
        .schedule(PlantLoad::Step {
            at_s: 5.0 * SAMPLE_PERIOD_S,
            torque_nm: 1.5,
        })
        .unwrap();
    let mut e = emu(EmuMode::Lockstep, 200);
    for k in 0..10u8 {
        if k == 5 {
            let l = LoadCommand::new(1.5, 0, true, 0);
            feed(&mut e, &Frame::LoadCommand(l).encode(node()), 0);
        }
        feed(&mut e, &command(VoltageVector::V2, true, k), 0);
        if k > 0 {
            plant.advance_period(VoltageVector::V2);
        } else {
            plant.advance(0.0, VoltageVector::V2);
        }
        assert_eq!(e.plant().state(), plant.state(), "k = {k}");
    }
    assert_eq!(e.plant().state().load_command_nm, 1.5);
    // Beyond the stand's rating: refused, counted, nothing changes.
    let l = LoadCommand::new(31.0, 0, true, 1);
    feed(&mut e, &Frame::LoadCommand(l).encode(node()), 0);
    feed(&mut e, &command(VoltageVector::V2, true, 10), 0);
    assert_eq!(e.stats().load_commands_refused, 1);
    assert_eq!(e.plant().state().load_command_nm, 1.5);
}

#[test]
fn load_command_acts_its_instant_after_the_boundary_where_the_offline_step_lands() {
    // Offline: a step scheduled 0.37 Ts (18.5 us, 37 steps of 500 ns) after
    // t_5, inside the period [t_5, t_6].
    let at_s = 5.0 * SAMPLE_PERIOD_S + 0.37 * SAMPLE_PERIOD_S;
    let mut plant = Plant::new(PlantConfig::default());
    plant
        .load_stand()
        .schedule(PlantLoad::Step {
            at_s,
            torque_nm: 1.5,
        })
        .unwrap();
    let mut e = emu(EmuMode::Lockstep, 200);
    let instant = LoadInstant::from_ns(18_500).unwrap();
    for k in 0..10u8 {
        if k == 5 {
            let l = LoadCommand::new(1.5, 0, true, 0).at_instant(instant);
            feed(&mut e, &Frame::LoadCommand(l).encode(node()), 0);
        }
        feed(&mut e, &command(VoltageVector::V2, true, k), 0);
        if k > 0 {
            plant.advance_period(VoltageVector::V2);
        } else {
            plant.advance(0.0, VoltageVector::V2);
        }
        // Bit for bit the offline plant, the split inside period 5 included.
        assert_eq!(e.plant().state(), plant.state(), "k = {k}");
        let expected_nm = if k >= 6 { 1.5 } else { 0.0 };
        assert_eq!(e.plant().state().load_command_nm, expected_nm, "k = {k}");
    }
}

#[test]
fn boot_up_resets_the_run_and_stopped_ends_it_with_an_acknowledgement() {
    let mut e = emu(EmuMode::Lockstep, 200);
    let (_, out) = feed(&mut e, &heartbeat(NodeState::BootUp), 0);
    assert!(
        matches!(out[0], Frame::DriveStatus(_)),
        "status before the answer"
    );
    assert!(matches!(
        out[1],
        Frame::Heartbeat(Heartbeat {
            state: NodeState::BootUp,
            ..
        })
    ));
    for k in 0..50u8 {
        feed(&mut e, &command(VoltageVector::V2, true, k), 0);
    }
    assert!(e.plant().state().omega_m_rad_s != 0.0);
    let (ev, out) = feed(&mut e, &heartbeat(NodeState::Stopped), 0);
    assert_eq!(ev, Event::RunEnded);
    assert!(out.is_empty(), "the acknowledgement waits for the trace");
    let mut acks = Vec::new();
    e.acknowledge_stop(&mut |f: &RawFrame| {
        acks.push(Frame::decode(f).unwrap().1);
        true
    });
    assert!(matches!(
        acks[0],
        Frame::Heartbeat(Heartbeat {
            state: NodeState::Stopped,
            ..
        })
    ));
    assert_eq!(e.runs().len(), 1);
    assert_eq!(e.runs()[0].points.len(), 50);
    assert_eq!(
        e.plant().state().omega_m_rad_s,
        0.0,
        "fresh plant for the next run"
    );
    // A sequence restart after boot-up is no gap.
    feed(&mut e, &heartbeat(NodeState::BootUp), 0);
    feed(&mut e, &command(VoltageVector::V2, true, 0), 0);
    assert_eq!(e.stats().sequence_gaps, 0);
    feed(&mut e, &command(VoltageVector::V2, true, 5), 0);
    assert_eq!(e.stats().sequence_gaps, 1);
}

proptest::proptest! {
    /// Any frame at all: an answer or a count, never a panic; only a valid
    /// Command of this node moves the plant.
    #[test]
    fn any_frame_is_handled_without_panic(
        id in 0u16..0x800,
        len in 0u8..=8,
        data in proptest::array::uniform8(proptest::prelude::any::<u8>()),
        free_running in proptest::prelude::any::<bool>(),
    ) {
        let mode = if free_running { EmuMode::FreeRunning } else { EmuMode::Lockstep };
        let mut e = emu(mode, 2);
        feed(&mut e, &command(VoltageVector::V2, true, 0), 0);
        let before = e.plant().state();
        let raw = RawFrame { id, len, data };
        let is_command = matches!(Frame::decode(&raw), Ok((n, Frame::Command(_))) if n == node());
        feed(&mut e, &raw, PERIOD_NS);
        feed(&mut e, &raw, 2 * PERIOD_NS);
        if !is_command {
            proptest::prop_assert_eq!(e.plant().state().time_s, before.time_s);
        }
    }
}

#[test]
fn free_running_acts_on_the_newest_of_several_queued_commands() {
    // Five Commands wait in the drive's queue (it was stalled): it answers
    // the newest only and counts the four it skipped; lockstep would have
    // answered each one.
    use pmsm_bus::{CanBus, IdFilter, InProcessBus, InProcessConfig};
    use pmsm_protocol::{can_id, Function};
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut e = emu(EmuMode::FreeRunning, 200);
    let mut drive_end = bus.endpoint(&e.rx_filters());
    let mut controller_end = bus.endpoint(&[IdFilter::exact(can_id(Function::Feedback, node()))]);
    for seq in 0..5 {
        controller_end
            .send(&command(VoltageVector::V1, true, seq))
            .unwrap();
    }
    let stop = std::sync::atomic::AtomicBool::new(false);
    e.run(
        &mut drive_end,
        &stop,
        pmsm_emu::EmuLimits {
            max_commands: Some(1),
            ..pmsm_emu::EmuLimits::default()
        },
    )
    .unwrap();
    assert_eq!(e.stats().commands, 1);
    assert_eq!(e.stats().stale_commands, 4);
    let raw = controller_end.try_recv().unwrap().expect("a Feedback");
    match Frame::decode(&raw).unwrap().1 {
        Frame::Feedback(fb) => assert_eq!(fb.sequence, 4),
        other => panic!("expected a Feedback, got {other:?}"),
    }
    assert!(
        controller_end.try_recv().unwrap().is_none(),
        "one answer only"
    );
}

#[test]
fn skipping_stale_commands_keeps_their_order_with_other_frames() {
    // Two Commands, then the controller's "stopped": the newer Command is
    // served before the run ends (not after, in a new run).
    use pmsm_bus::{CanBus, IdFilter, InProcessBus, InProcessConfig};
    use pmsm_protocol::{can_id, Function};
    let bus = InProcessBus::new(InProcessConfig::default());
    let mut e = emu(EmuMode::FreeRunning, 200);
    let mut drive_end = bus.endpoint(&e.rx_filters());
    let mut controller_end = bus.endpoint(&[
        IdFilter::exact(can_id(Function::Feedback, node())),
        IdFilter::exact(can_id(Function::Heartbeat, node())),
    ]);
    controller_end
        .send(&command(VoltageVector::V1, true, 0))
        .unwrap();
    controller_end
        .send(&command(VoltageVector::V0, false, 1))
        .unwrap();
    controller_end.send(&heartbeat(NodeState::Stopped)).unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    e.run(
        &mut drive_end,
        &stop,
        pmsm_emu::EmuLimits {
            max_runs: Some(1),
            duration: Some(std::time::Duration::from_secs(2)),
            ..pmsm_emu::EmuLimits::default()
        },
    )
    .unwrap();
    assert_eq!(e.stats().stale_commands, 1);
    assert_eq!(e.stats().runs_finished, 1);
    assert_eq!(
        e.runs()[0].points.len(),
        1,
        "the newest Command, in the run"
    );
    let mut frames = Vec::new();
    while let Some(raw) = controller_end.try_recv().unwrap() {
        frames.push(Frame::decode(&raw).unwrap().1);
    }
    let feedback = frames
        .iter()
        .position(|f| matches!(f, Frame::Feedback(fb) if fb.sequence == 1))
        .expect("Feedback 1");
    let stopped = frames
        .iter()
        .position(|f| matches!(f, Frame::Heartbeat(h) if h.state == NodeState::Stopped))
        .expect("the stop acknowledged");
    assert!(feedback < stopped);
}

#[test]
fn no_period_carries_more_than_one_slow_frame() {
    // Defaults: status every 400 periods, load feedback every 20, heartbeat
    // every 2000, all first due in period 0.
    let mut e = emu(EmuMode::Lockstep, 200);
    let periods = 6000u32;
    let (mut status, mut load, mut heartbeats) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..periods {
        let (_, out) = feed(&mut e, &command(VoltageVector::V0, true, k as u8), 0);
        let slow: Vec<&Frame> = out
            .iter()
            .filter(|f| !matches!(f, Frame::Feedback(_)))
            .collect();
        assert!(slow.len() <= 1, "period {k} carried {slow:?}");
        match slow.first() {
            Some(Frame::DriveStatus(_)) => status.push(k),
            Some(Frame::LoadFeedback(_)) => load.push(k),
            Some(Frame::Heartbeat(_)) => heartbeats.push(k),
            Some(other) => panic!("unexpected frame {other:?}"),
            None => {}
        }
    }
    // In period 0 all three were due: they went out one period apart, and
    // then each kept its own interval.
    assert_eq!(status[..3], [0, 400, 800]);
    assert_eq!(load[..3], [1, 21, 41]);
    assert_eq!(heartbeats, [2, 2002, 4002]);
    assert_eq!(status.len(), 15);
    // Load feedback yields to status where they meet, and keeps coming
    // every 20 to 21 periods.
    assert!(load.windows(2).all(|w| (20..=21).contains(&(w[1] - w[0]))));
    assert!(load.len() >= 285);
}
